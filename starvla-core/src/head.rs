//! The inner contract, second half: an action head reads [`BackboneOutput`] and returns losses
//! (training) or sampled normalised actions (inference).

use burn::tensor::{Tensor, TensorData, backend::Backend};

use crate::backbone::{Backbone, BackboneOutput};
use crate::error::{Error, Result};
use crate::example::Example;
use crate::framework::Losses;

/// The non-visual part of a batch, as tensors: action targets, their mask, and the state.
#[derive(Debug, Clone)]
pub struct ActionBatch<B: Backend> {
    /// Normalised targets `[B, T, D]`, padded to the model's action dim (training only).
    pub actions: Option<Tensor<B, 3>>,
    /// `[B, 1, D]`: 1 at real dimensions, 0 at padding. Every loss multiplies by it.
    pub action_mask: Tensor<B, 3>,
    /// Normalised state `[B, 1, D_state]`, padded to the model's state dim.
    pub state: Option<Tensor<B, 3>>,
}

impl<B: Backend> ActionBatch<B> {
    /// Builds the tensors of a batch, padding actions to `action_dim` and state to `state_dim`.
    /// With `need_actions`, every example must carry a chunk of exactly `horizon` steps.
    pub fn from_examples(
        examples: &[Example],
        horizon: usize,
        action_dim: usize,
        state_dim: Option<usize>,
        need_actions: bool,
        device: &B::Device,
    ) -> Result<Self> {
        let b = examples.len();
        let mut mask = Vec::with_capacity(b * action_dim);
        let mut actions = Vec::with_capacity(b * horizon * action_dim);
        for (i, ex) in examples.iter().enumerate() {
            let real_dims = match &ex.action {
                Some(a) => a.cols(),
                None => ex.action_mask.as_ref().map_or(action_dim, |m| m.len()),
            };
            if real_dims > action_dim {
                return Err(Error::Input(format!("example {i}: action has {real_dims} dims, the model has {action_dim}")));
            }
            let ex_mask: Vec<bool> = match &ex.action_mask {
                Some(m) => {
                    let mut m = m.clone();
                    m.resize(action_dim, false);
                    m
                }
                None => (0..action_dim).map(|d| d < real_dims).collect(),
            };
            mask.extend(ex_mask.iter().map(|&v| if v { 1.0f32 } else { 0.0 }));
            if need_actions {
                let a = ex.require_action(i)?;
                if a.rows() != horizon {
                    return Err(Error::Input(format!("example {i}: action chunk has {} steps, the model predicts {horizon}", a.rows())));
                }
                let (padded, _) = a.pad_cols(action_dim, 0.0)?;
                actions.extend_from_slice(padded.as_slice());
            }
        }
        let state = match state_dim {
            Some(ds) => {
                let mut s = Vec::with_capacity(b * ds);
                for (i, ex) in examples.iter().enumerate() {
                    let st = ex.state.as_ref().ok_or_else(|| Error::Input(format!("example {i} has no `state`, the model needs one")))?;
                    let (padded, _) =
                        st.pad_cols(ds, 0.0).map_err(|_| Error::Input(format!("example {i}: state has {} dims, the model has {ds}", st.cols())))?;
                    s.extend_from_slice(padded.as_slice());
                }
                Some(Tensor::from_data(TensorData::new(s, [b, 1, ds]), device))
            }
            None => None,
        };
        Ok(Self {
            actions: need_actions.then(|| Tensor::from_data(TensorData::new(actions, [b, horizon, action_dim]), device)),
            action_mask: Tensor::from_data(TensorData::new(mask, [b, 1, action_dim]), device),
            state,
        })
    }

    /// The targets, or an error when the batch was built for inference.
    pub fn require_actions(&self) -> Result<&Tensor<B, 3>> {
        self.actions.as_ref().ok_or_else(|| Error::Input("training needs action targets".into()))
    }
}

/// An action head (OFT, GR00T, PI, FAST, ...).
pub trait ActionHead<B: Backend> {
    /// Text this head appends to an example's prompt (default: nothing).
    fn prompt_suffix(&self, _example: &Example) -> Result<String> {
        Ok(String::new())
    }

    /// Tokens whose positions this head reads (default: none).
    fn named_tokens(&self) -> Vec<String> {
        Vec::new()
    }

    /// Training losses for a batch.
    fn loss(&self, backbone: &BackboneOutput<B>, batch: &ActionBatch<B>) -> Result<Losses<B>>;

    /// Normalised actions `[B, T, D]` for a batch.
    fn sample(&self, backbone: &BackboneOutput<B>, batch: &ActionBatch<B>) -> Result<Tensor<B, 3>>;

    /// A head that answers in the backbone's own tokens (FAST) trains through the backbone's
    /// language model instead of reading its states: `Some` replaces `encode` + [`Self::loss`].
    fn token_loss(&self, _backbone: &dyn Backbone<B>, _examples: &[Example]) -> Option<Result<Losses<B>>> {
        None
    }

    /// Inference of a token-answering head: `Some` replaces `encode` + [`Self::sample`]; the
    /// chunk is made on `device`.
    fn token_sample(&self, _backbone: &dyn Backbone<B>, _examples: &[Example], _device: &B::Device) -> Option<Result<Tensor<B, 3>>> {
        None
    }
}

/// Mean of `|pred - target|` (or squared) over real dimensions only: the masked losses every
/// head uses so that padded action dimensions never contribute.
pub fn masked_mean_error<B: Backend>(pred: Tensor<B, 3>, target: Tensor<B, 3>, mask: Tensor<B, 3>, squared: bool) -> Tensor<B, 1> {
    let [_, t, _] = pred.dims();
    // The error and its mean in f32 whatever the head's precision.
    let f32 = burn::tensor::DType::F32;
    let diff = crate::nn::in_dtype(pred, f32) - crate::nn::in_dtype(target, f32);
    let err = if squared { diff.clone() * diff } else { diff.abs() };
    let weighted = err * mask.clone();
    let count = mask.sum().mul_scalar(t as f64).clamp_min(1.0);
    weighted.sum() / count
}
