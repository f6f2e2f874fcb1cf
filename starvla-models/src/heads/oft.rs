//! **OFT** (StarVLA's `QwenOFT`, after OpenVLA-OFT, Kim et al. 2025): parallel decoding of a whole
//! action chunk by L1 regression. The prompt gets `" Please predict the next {T} robot actions:
//! <action>X...X<action>."` with `T` placeholder tokens; the last layer's hidden state at each
//! placeholder goes through a per-token MLPResNet to one action. With `state_as_text` (StarVLA:
//! whenever the batch carries a state, i.e. `datasets.vla_data.include_state`), the normalised
//! state is written into the prompt first, pi0.5 style: `"{instr} [STATE] b1 ... bD [ACTION]"`,
//! `b_i` its bin among 256 uniform bins over [-1, 1] ([`state_text`]).

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{DType, Tensor, activation::relu, backend::Backend};
use starvla_core::config::{ActionModelConfig, OftConfig};
use starvla_core::head::{ActionBatch, ActionHead, masked_mean_error};
use starvla_core::nn::{LayerNorm, LayerNormConfig};
use starvla_core::{BackboneOutput, Error, Example, Losses, Result};

use super::gather::gather_positions;

/// The placeholder the OFT prompt repeats `T` times.
pub const OFT_PLACEHOLDER: &str = "<|action_pad|>";

/// Bins of the discretised state text (StarVLA's and openpi's `state2str_transform`).
pub const STATE_BINS: usize = 256;

/// The bin of each state value: `np.digitize(x, np.linspace(-1, 1, 257)[:-1]) - 1`, i.e. the
/// number of the 256 left edges `-1 + 2i/256` that are `<= x`, minus one, clipped to
/// `0..=255`. The edges are exact in binary, so counting them in f64 is exactly numpy's answer
/// for every f32 input; the one difference is below -1, where numpy gives -1 and we clip to 0
/// (a state normalised past its q01 is the lowest bin, not a token the prompt never had).
/// NaN or infinite values are an error naming the dimension.
pub fn discretize_state(state: &[f32]) -> Result<Vec<usize>> {
    let step = 2.0 / STATE_BINS as f64;
    state
        .iter()
        .enumerate()
        .map(|(i, &x)| {
            if !x.is_finite() {
                return Err(Error::Input(format!("state dimension {i} is {x}: the OFT state text needs finite values")));
            }
            let x = x as f64;
            let edges_below = (0..STATE_BINS).filter(|&k| -1.0 + k as f64 * step <= x).count();
            Ok(edges_below.saturating_sub(1))
        })
        .collect()
}

/// `" [STATE] b1 ... bD [ACTION]"`: what StarVLA appends to the instruction for a state row.
pub fn state_text(state: &[f32]) -> Result<String> {
    let bins: Vec<String> = discretize_state(state)?.iter().map(usize::to_string).collect();
    Ok(format!(" [STATE] {} [ACTION]", bins.join(" ")))
}

/// Config of [`OftHead`].
#[derive(Config, Debug)]
pub struct OftHeadConfig {
    /// Width of the backbone's hidden states.
    pub input_dim: usize,
    /// Width inside the MLPResNet (StarVLA: twice the input width).
    pub hidden_dim: usize,
    /// Action dimensions (padded maximum for cross-embodiment).
    pub action_dim: usize,
    /// Chunk length `T`.
    pub action_horizon: usize,
    #[config(default = 2)]
    pub num_blocks: usize,
    #[config(default = "OFT_PLACEHOLDER.to_string()")]
    pub placeholder: String,
    /// Write each example's state into the prompt as discretised text ([`state_text`]).
    #[config(default = false)]
    pub state_as_text: bool,
}

/// `x + relu(fc(norm(x)))`.
#[derive(Module, Debug)]
pub struct MlpResNetBlock<B: Backend> {
    pub norm: LayerNorm<B>,
    pub fc: Linear<B>,
}

/// OFT's per-token MLPResNet regression head.
#[derive(Module, Debug)]
pub struct OftHead<B: Backend> {
    pub layer_norm1: LayerNorm<B>,
    pub fc1: Linear<B>,
    pub blocks: Vec<MlpResNetBlock<B>>,
    pub layer_norm2: LayerNorm<B>,
    pub fc2: Linear<B>,
    pub action_horizon: usize,
    pub placeholder: String,
    pub state_as_text: bool,
}

/// StarVLA's QwenOFT chunk length when `framework.action_model` gives none.
pub const OFT_DEFAULT_HORIZON: usize = 8;

impl OftHeadConfig {
    /// The OFT head's config from the shared keys of `framework.action_model` (`am`) and the OFT
    /// section (`oft`), reading states of width `backbone_hidden`.
    pub fn from_section(am: &ActionModelConfig, oft: &OftConfig, backbone_hidden: usize) -> Self {
        let hidden = oft.action_hidden_dim.unwrap_or(2 * backbone_hidden);
        Self::new(backbone_hidden, hidden, am.padded_action_dim(), am.horizon_or(OFT_DEFAULT_HORIZON))
    }

    pub fn init<B: Backend>(&self, device: &B::Device) -> OftHead<B> {
        OftHead {
            layer_norm1: LayerNormConfig::new(self.input_dim).init(device),
            fc1: LinearConfig::new(self.input_dim, self.hidden_dim).init(device),
            blocks: (0..self.num_blocks)
                .map(|_| MlpResNetBlock {
                    norm: LayerNormConfig::new(self.hidden_dim).init(device),
                    fc: LinearConfig::new(self.hidden_dim, self.hidden_dim).init(device),
                })
                .collect(),
            layer_norm2: LayerNormConfig::new(self.hidden_dim).init(device),
            fc2: LinearConfig::new(self.hidden_dim, self.action_dim).init(device),
            action_horizon: self.action_horizon,
            placeholder: self.placeholder.clone(),
            state_as_text: self.state_as_text,
        }
    }
}

impl<B: Backend> OftHead<B> {
    /// `[B, T, H]` placeholder states -> `[B, T, D]` actions.
    pub fn forward(&self, x: Tensor<B, 3>) -> Tensor<B, 3> {
        let mut x = relu(self.fc1.forward(self.layer_norm1.forward(x)));
        for block in &self.blocks {
            x = x.clone() + relu(block.fc.forward(block.norm.forward(x)));
        }
        self.fc2.forward(self.layer_norm2.forward(x))
    }

    /// The actions `[B, T, D]` in f32, computed in the parameters' dtype (f32, or bf16 beside a
    /// bf16 backbone).
    fn predict(&self, backbone: &BackboneOutput<B>) -> Result<Tensor<B, 3>> {
        let positions = backbone.positions(&self.placeholder)?;
        let dtype = self.fc1.weight.val().dtype();
        let states = gather_positions(&backbone.last_hidden_in(dtype), positions, self.action_horizon)?;
        Ok(starvla_core::nn::in_dtype(self.forward(states), DType::F32))
    }
}

impl<B: Backend> ActionHead<B> for OftHead<B> {
    fn prompt_suffix(&self, example: &Example) -> Result<String> {
        let state = if self.state_as_text {
            let st = example
                .state
                .as_ref()
                .ok_or_else(|| Error::Input("example has no `state`, but datasets.vla_data.include_state makes OFT write it into the prompt".into()))?;
            // StarVLA reads `state[0]`, the current row of the `[1, D]` state.
            let row = st
                .as_slice()
                .get(..st.cols())
                .filter(|r| !r.is_empty())
                .ok_or_else(|| Error::Input("example `state` is empty: the OFT state text needs one row".into()))?;
            state_text(row)?
        } else {
            String::new()
        };
        Ok(format!("{state} Please predict the next {} robot actions: <action>{}<action>.", self.action_horizon, self.placeholder.repeat(self.action_horizon)))
    }

    fn named_tokens(&self) -> Vec<String> {
        vec![self.placeholder.clone()]
    }

    fn loss(&self, backbone: &BackboneOutput<B>, batch: &ActionBatch<B>) -> Result<Losses<B>> {
        let pred = self.predict(backbone)?;
        let target = batch.require_actions()?.clone();
        Ok(Losses::action(masked_mean_error(pred, target, batch.action_mask.clone(), false)))
    }

    fn sample(&self, backbone: &BackboneOutput<B>, _batch: &ActionBatch<B>) -> Result<Tensor<B, 3>> {
        self.predict(backbone)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_text_is_starvla_digitize_with_clipping() {
        // Edges -1 + k/128: -1 is bin 0, 1 - 1/128 starts bin 255, 1 is bin 255; 0 starts bin
        // 128 and the largest f32 below 0 is still 127; beyond [-1, 1] clips to 0 and 255.
        let below_zero = f32::from_bits(0.0f32.to_bits() | 0x8000_0001);
        let s = state_text(&[-1.0, 1.0, 0.0, below_zero, -0.5, 0.1, 0.8, 1.0 - 1.0 / 128.0, -1.5, 7.0]).unwrap();
        assert_eq!(s, " [STATE] 0 255 128 127 64 140 230 255 0 255 [ACTION]");
        // StarVLA's docstring example: [-0.5, 0.1, 0.8] -> "95 133 203" is for a different
        // formula; np.digitize over linspace(-1, 1, 257)[:-1] gives 64 140 230, checked by
        // `floor((x + 1) * 128)` away from edges.
        for x in [-0.999f32, -0.3, 0.25, 0.61, 0.9999] {
            let b = discretize_state(&[x]).unwrap()[0];
            assert_eq!(b, ((x as f64 + 1.0) * 128.0).floor() as usize, "{x}");
        }
        let err = state_text(&[0.0, f32::NAN]).unwrap_err().to_string();
        assert!(err.contains("state dimension 1"), "{err}");
    }

    #[test]
    fn prompt_carries_the_state_only_when_configured() {
        let dev = Default::default();
        let img = starvla_core::RgbImage::new(1, 1, vec![0, 0, 0]).unwrap();
        let ex = Example::new(vec![img], "pick").with_state(starvla_core::Matrix::from_rows(&[vec![-1.0, 0.0, 1.0]]).unwrap());
        let plain = OftHeadConfig::new(4, 8, 2, 2).with_placeholder("X".into()).init::<burn::backend::NdArray<f32>>(&dev);
        assert_eq!(plain.prompt_suffix(&ex).unwrap(), " Please predict the next 2 robot actions: <action>XX<action>.");
        let with_state = OftHeadConfig::new(4, 8, 2, 2).with_placeholder("X".into()).with_state_as_text(true).init::<burn::backend::NdArray<f32>>(&dev);
        assert_eq!(with_state.prompt_suffix(&ex).unwrap(), " [STATE] 0 128 255 [ACTION] Please predict the next 2 robot actions: <action>XX<action>.");
        let bare = Example::new(vec![starvla_core::RgbImage::new(1, 1, vec![0, 0, 0]).unwrap()], "pick");
        let err = with_state.prompt_suffix(&bare).unwrap_err().to_string();
        assert!(err.contains("no `state`") && err.contains("include_state"), "{err}");
    }
}
