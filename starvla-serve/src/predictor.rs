//! What the server drives: a [`Predictor`] answers batches of examples with action chunks in
//! robot units. The real one is starvla-models' [`Policy`] (a run directory loaded strictly,
//! normalisation, `predict_action`, un-normalisation); [`StandIn`] is a free deterministic
//! stand-in for tests and the benchmark.

use burn::tensor::backend::Backend;
use starvla_core::example::{Example, Matrix};
use starvla_models::frameworks::AnyFramework;
use starvla_models::policy::Policy;

use crate::error::{Error, Result};

/// What the metadata message tells a client about the model.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictorInfo {
    /// Actions per chunk (`T`).
    pub action_chunk_size: usize,
    /// Action dimensions the model predicts (`D`, padded maximum for cross-embodiment models).
    pub action_dim: usize,
    pub state_dim: Option<usize>,
    /// Embodiment tags of the statistics, in file order.
    pub unnorm_keys: Vec<String>,
    /// The key used when a request sends none (the only one, when there is exactly one).
    pub default_unnorm_key: Option<String>,
    /// Any further metadata entries (StarVLA's keys), as JSON.
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// A model that answers batches of examples with un-normalised actions.
///
/// `unnorm_keys[i]` is the embodiment of `examples[i]`, already checked against
/// [`PredictorInfo::unnorm_keys`]. The result holds one `[T, D_tag]` matrix per example.
pub trait Predictor: Send + 'static {
    fn info(&self) -> PredictorInfo;
    fn predict(&mut self, examples: &[Example], unnorm_keys: &[String]) -> Result<Vec<Matrix>>;
}

impl<B: Backend> Predictor for Policy<B>
where
    AnyFramework<B>: Send,
{
    fn info(&self) -> PredictorInfo {
        let p = Policy::info(self);
        let mut extra = serde_json::Map::new();
        if let Some((dir, step)) = &p.checkpoint {
            let run = starvla_core::checkpoint::RunDir::open(dir).map(|r| r.model_path(*step).display().to_string());
            extra.insert("ckpt_path".into(), run.unwrap_or_else(|_| dir.display().to_string()).into());
        }
        extra.insert("framework".into(), p.framework.clone().into());
        extra.insert("training_data_mix".into(), p.data_mix.clone().into());
        let image_size = p.image_size.map(|s| s.to_vec());
        extra.insert("training_obs_image_size".into(), image_size.clone().into());
        extra.insert(
            "eval_image_contract".into(),
            serde_json::json!({
                "dtype": "uint8", "layout": "HWC", "channels": "RGB",
                "image_size": image_size,
                "camera_order": "as in training: primary cameras first, wrist cameras last",
                "resize": "the server resizes to training_obs_image_size (bicubic) as the training data pipeline did; send that size to skip it"
            }),
        );
        extra.insert("action_norm".into(), p.action_norm.as_str().into());
        extra.insert("state_norm".into(), p.state_norm.as_str().into());
        PredictorInfo {
            action_chunk_size: p.action_chunk_size,
            action_dim: p.action_dim,
            state_dim: p.state_dim,
            unnorm_keys: p.unnorm_keys.clone(),
            default_unnorm_key: p.default_unnorm_key.clone(),
            extra,
        }
    }

    fn predict(&mut self, examples: &[Example], unnorm_keys: &[String]) -> Result<Vec<Matrix>> {
        let keys: Vec<&str> = unnorm_keys.iter().map(String::as_str).collect();
        Policy::predict(self, examples, &keys).map_err(|e| Error::Model(e.to_string()))
    }
}

/// A deterministic stand-in for tests and the benchmark: every action of example `i` is
/// `mean(first pixel of image 0) / 255 + 0.001 * (t * D + d)`, so a reply can be matched to its
/// request; costs nothing.
pub struct StandIn {
    pub info: PredictorInfo,
}

impl StandIn {
    pub fn new(horizon: usize, action_dim: usize, unnorm_keys: &[&str]) -> Self {
        let unnorm_keys: Vec<String> = unnorm_keys.iter().map(|s| s.to_string()).collect();
        Self {
            info: PredictorInfo {
                action_chunk_size: horizon,
                action_dim,
                state_dim: None,
                default_unnorm_key: (unnorm_keys.len() == 1).then(|| unnorm_keys[0].clone()),
                unnorm_keys,
                extra: Default::default(),
            },
        }
    }

    /// The value the stand-in answers for `ex` at `(t, d)`.
    pub fn expected(ex: &Example, t: usize, d: usize, action_dim: usize) -> f32 {
        let p = ex.images[0].pixel(0, 0);
        (p[0] as f32 + p[1] as f32 + p[2] as f32) / (3.0 * 255.0) + 0.001 * (t * action_dim + d) as f32
    }
}

impl Predictor for StandIn {
    fn info(&self) -> PredictorInfo {
        self.info.clone()
    }

    fn predict(&mut self, examples: &[Example], _unnorm_keys: &[String]) -> Result<Vec<Matrix>> {
        let (t, d) = (self.info.action_chunk_size, self.info.action_dim);
        examples
            .iter()
            .map(|ex| {
                let data = (0..t * d).map(|k| Self::expected(ex, k / d, k % d, d)).collect();
                Matrix::new(t, d, data).map_err(|e| Error::Model(e.to_string()))
            })
            .collect()
    }
}
