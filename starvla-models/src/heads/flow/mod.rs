//! The flow-matching action head shared by GR00T and PI (GR00T N1.5's `FlowmatchingActionHead`,
//! StarVLA's `LayerwiseFlowmatchingActionHead`): a DiT over `[state? | future tokens | action
//! tokens]` that predicts the velocity `action - noise` of the straight path
//! `x_t = (1 - t) noise + t action`, trained by MSE (pi0's flow matching) and sampled by Euler.
//!
//! What the two heads differ in is data, not code: GR00T cross-attends the last VLM layer and
//! decodes the DiT's AdaLN output; PI gives block `i` VLM layer `i` of the last `L` (optionally
//! through per-layer projectors, QwenPI_v3) and decodes the last block's output. See
//! [`super::gr00t`] and [`super::pi`] for the presets.

pub mod config;
pub mod dit;
pub mod encoders;
pub mod rtc;
pub mod time;

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig, Initializer, Linear, LinearConfig};
use burn::tensor::{Bool, DType, Distribution, Int, Tensor, TensorData, backend::Backend};
use dit::{Dit, DitConfig, DitEncoder, EncoderKv};
use starvla_core::head::{ActionBatch, ActionHead, masked_mean_error};
use starvla_core::nn::{LayerNorm, LayerNormConfig};
use starvla_core::{BackboneOutput, Error, Losses, Result};

pub use encoders::{ActionEncoder, ActionEncoderConfig, Mlp, MlpConfig, sinusoidal_encoding};
pub use rtc::{PrefixSchedule, RtcMode, RtcOptions, prefix_weights};
pub use time::{SplitMix64, device_flow_times, sample_flow_times};

/// Which VLM states the DiT reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Conditioning {
    /// The last layer, whole sequence, for every cross-attention block (GR00T).
    LastLayer,
    /// The last `num_layers` layers, block `i` reads layer `i` (StarVLA's layer-wise PI).
    Layerwise,
}

/// Config of [`FlowMatchingHead`]; from the YAML in [`config`], presets in [`super::gr00t`] and
/// [`super::pi`].
#[derive(Config, Debug)]
pub struct FlowMatchingHeadConfig {
    /// The DiT; its `inner_dim()` is the token width (`input_embedding_dim`).
    pub dit: DitConfig,
    pub conditioning: Conditioning,
    /// Decode the last block's output (PI, `return_pre_output=True`) instead of the DiT's
    /// AdaLN + `proj_out_2` output (GR00T).
    pub pre_output: bool,
    /// Action dimensions (padded maximum).
    pub action_dim: usize,
    /// Chunk length `T`.
    pub action_horizon: usize,
    /// State dimensions; `None`: no state token.
    pub state_dim: Option<usize>,
    /// Hidden width of the state encoder and the action decoder (`hidden_size`, 1024).
    #[config(default = 1024)]
    pub hidden_size: usize,
    /// Width of the backbone's states; per-layer projectors map it to the DiT's
    /// `cross_attention_dim` when `project_layers` is set (QwenPI_v3).
    pub backbone_hidden: usize,
    /// QwenPI_v3: one LayerNorm + Linear per VLM layer, backbone width -> DiT width.
    #[config(default = false)]
    pub project_layers: bool,
    /// Learned "future" tokens between state and actions (`num_target_vision_tokens`).
    #[config(default = 32)]
    pub num_target_vision_tokens: usize,
    #[config(default = true)]
    pub add_pos_embed: bool,
    #[config(default = 1024)]
    pub max_seq_len: usize,
    #[config(default = 1.5)]
    pub noise_beta_alpha: f64,
    #[config(default = 1.0)]
    pub noise_beta_beta: f64,
    #[config(default = 0.999)]
    pub noise_s: f64,
    #[config(default = 1000)]
    pub num_timestep_buckets: usize,
    #[config(default = 4)]
    pub num_inference_timesteps: usize,
    /// Each batch is repeated this many times in the loss, each copy with its own noise and time
    /// (the VLM states are repeated, not recomputed).
    #[config(default = 1)]
    pub repeated_diffusion_steps: usize,
}

/// One entry of a QwenPI_v3 projector `nn.Sequential(LayerNorm, Linear)` (paths `.0.*`, `.1.*`).
#[derive(Module, Debug)]
pub enum ProjectorLayer<B: Backend> {
    Norm(LayerNorm<B>),
    Linear(Linear<B>),
}

/// The numbers the head runs by (not parameters).
#[derive(Debug, Clone, PartialEq)]
pub struct FlowSettings {
    pub conditioning: Conditioning,
    pub pre_output: bool,
    pub action_dim: usize,
    pub action_horizon: usize,
    pub noise_beta_alpha: f64,
    pub noise_beta_beta: f64,
    pub noise_s: f64,
    pub num_timestep_buckets: usize,
    pub num_inference_timesteps: usize,
    pub repeated_diffusion_steps: usize,
}

/// The GR00T / PI flow-matching head; parameter names as StarVLA's `action_model.*`.
#[derive(Module, Debug)]
pub struct FlowMatchingHead<B: Backend> {
    pub model: Dit<B>,
    pub state_encoder: Option<Mlp<B>>,
    pub action_encoder: ActionEncoder<B>,
    pub action_decoder: Mlp<B>,
    /// `[num_target_vision_tokens, W]`
    pub future_tokens: Embedding<B>,
    /// `[max_seq_len, W]` over the action tokens.
    pub position_embedding: Option<Embedding<B>>,
    /// QwenPI_v3's `project_layers` (empty = identity).
    pub project_layers: Vec<Vec<ProjectorLayer<B>>>,
    pub settings: FlowSettings,
}

impl FlowMatchingHeadConfig {
    /// Checks the numbers a head cannot run with; `file` names the config the numbers came from.
    pub fn validate_in(&self, file: &str) -> Result<()> {
        let bad = |key: &str, m: String| Err(Error::config(file, format!("framework.action_model.{key}"), m));
        if self.action_horizon == 0 {
            return bad("action_horizon", "must be positive".into());
        }
        if self.action_dim == 0 {
            return bad("action_dim", "must be positive".into());
        }
        if self.num_inference_timesteps == 0 {
            return bad("num_inference_timesteps", "must be at least 1".into());
        }
        if self.repeated_diffusion_steps == 0 {
            return bad("repeated_diffusion_steps", "must be at least 1".into());
        }
        if self.add_pos_embed && self.action_horizon > self.max_seq_len {
            return bad("max_seq_len", format!("{} is shorter than action_horizon {}", self.max_seq_len, self.action_horizon));
        }
        if !(self.noise_beta_alpha > 0.0 && self.noise_beta_beta > 0.0) {
            return bad("noise_beta_alpha", format!("{} and noise_beta_beta {} must be > 0", self.noise_beta_alpha, self.noise_beta_beta));
        }
        if !(self.noise_s > 0.0 && self.noise_s <= 1.0) {
            return bad("noise_s", format!("{} is not in (0, 1]", self.noise_s));
        }
        if self.dit.num_layers == 0 || self.dit.inner_dim() == 0 {
            return bad("diffusion_model_cfg", "num_layers, num_attention_heads and attention_head_dim must be positive".into());
        }
        Ok(())
    }

    /// [`Self::validate_in`] for a config built in code.
    pub fn validate(&self) -> Result<()> {
        self.validate_in("<code>")
    }

    pub fn init<B: Backend>(&self, device: &B::Device) -> Result<FlowMatchingHead<B>> {
        self.validate()?;
        let w = self.dit.inner_dim();
        let normal = Initializer::Normal { mean: 0.0, std: 0.02 };
        let cross = self.dit.cross_attention_dim.unwrap_or(w);
        let project_layers = if self.project_layers {
            (0..self.dit.num_layers)
                .map(|_| {
                    vec![
                        ProjectorLayer::Norm(LayerNormConfig::new(self.backbone_hidden).init(device)),
                        ProjectorLayer::Linear(LinearConfig::new(self.backbone_hidden, cross).init(device)),
                    ]
                })
                .collect()
        } else {
            Vec::new()
        };
        let decoder_in = if self.pre_output { w } else { self.dit.output_dim };
        Ok(FlowMatchingHead {
            model: self.dit.init(device),
            state_encoder: self.state_dim.map(|s| MlpConfig::new(s, self.hidden_size, w).init(device)),
            action_encoder: ActionEncoderConfig::new(self.action_dim, w).init(device),
            action_decoder: MlpConfig::new(decoder_in, self.hidden_size, self.action_dim).init(device),
            future_tokens: EmbeddingConfig::new(self.num_target_vision_tokens, w).with_initializer(normal.clone()).init(device),
            position_embedding: self.add_pos_embed.then(|| EmbeddingConfig::new(self.max_seq_len, w).with_initializer(normal).init(device)),
            project_layers,
            settings: FlowSettings {
                conditioning: self.conditioning,
                pre_output: self.pre_output,
                action_dim: self.action_dim,
                action_horizon: self.action_horizon,
                noise_beta_alpha: self.noise_beta_alpha,
                noise_beta_beta: self.noise_beta_beta,
                noise_s: self.noise_s,
                num_timestep_buckets: self.num_timestep_buckets,
                num_inference_timesteps: self.num_inference_timesteps,
                repeated_diffusion_steps: self.repeated_diffusion_steps,
            },
        })
    }
}

/// The VLM states and mask the DiT reads for one batch.
#[derive(Debug, Clone)]
pub struct Condition<B: Backend> {
    /// One entry (GR00T) or one per DiT block (PI), each `[B, S, Dc]`.
    pub layers: Vec<Tensor<B, 3>>,
    /// `[B, S]`, `true` at real tokens.
    pub mask: Tensor<B, 2, Bool>,
    /// The state token input `[B, 1, Ds]`, when the head has a state encoder.
    pub state: Option<Tensor<B, 3>>,
    /// `[B, 1, D]` real action dimensions.
    pub action_mask: Tensor<B, 3>,
}

impl<B: Backend> Condition<B> {
    /// Batch size.
    pub fn batch(&self) -> usize {
        self.mask.dims()[0]
    }

    /// Every tensor tiled `r` times along the batch (torch's `.repeat(r, 1, 1)`).
    pub fn repeat(&self, r: usize) -> Self {
        if r == 1 {
            return self.clone();
        }
        Self { layers: self.layers.iter().map(|l| l.clone().repeat_dim(0, r)).collect(), ..self.repeat_without_states(r) }
    }

    /// [`Self::repeat`] without the VLM states (`layers` empty): for a DiT given keys and values
    /// computed from the unrepeated states ([`EncoderKv::repeat`]), which is all it reads them for.
    pub fn repeat_without_states(&self, r: usize) -> Self {
        Self {
            layers: Vec::new(),
            mask: self.mask.clone().repeat_dim(0, r),
            state: self.state.as_ref().map(|s| s.clone().repeat_dim(0, r)),
            action_mask: self.action_mask.clone().repeat_dim(0, r),
        }
    }
}

impl<B: Backend> FlowMatchingHead<B> {
    /// The DiT token width.
    pub fn width(&self) -> usize {
        self.model.inner_dim()
    }

    pub fn device(&self) -> B::Device {
        self.future_tokens.weight.device()
    }

    /// The dtype of the parameters (f32, or bf16 beside a bf16 backbone): the DiT runs in it; the
    /// flow path, the noise, the times and the loss stay f32.
    pub fn dtype(&self) -> DType {
        self.future_tokens.weight.val().dtype()
    }

    /// Picks (and projects) the VLM states this head reads from a backbone's output.
    pub fn condition(&self, backbone: &BackboneOutput<B>, batch: &ActionBatch<B>) -> Result<Condition<B>> {
        let dtype = self.dtype();
        let layers = match self.settings.conditioning {
            Conditioning::LastLayer => vec![backbone.last_hidden_in(dtype)],
            Conditioning::Layerwise => {
                let n = self.model.transformer_blocks.len();
                let layers = backbone.last_layers_in(n, dtype)?;
                if self.project_layers.is_empty() {
                    layers
                } else {
                    layers
                        .into_iter()
                        .zip(&self.project_layers)
                        .map(|(h, proj)| {
                            proj.iter().fold(h, |x, l| match l {
                                ProjectorLayer::Norm(n) => n.forward(x),
                                ProjectorLayer::Linear(lin) => lin.forward(x),
                            })
                        })
                        .collect()
                }
            }
        };
        let state = match (&self.state_encoder, &batch.state) {
            (Some(_), Some(s)) => Some(s.clone()),
            (Some(_), None) => return Err(Error::Input("the action head has a state encoder but the batch has no state".into())),
            (None, Some(_)) => return Err(Error::Input("the batch has a state but the action head was built without `state_dim`".into())),
            (None, None) => None,
        };
        let action_mask = batch.action_mask.clone();
        let [_, _, d] = action_mask.dims();
        if d != self.settings.action_dim {
            return Err(Error::Input(format!("batch has {d} action dims, the head {}", self.settings.action_dim)));
        }
        Ok(Condition { layers, mask: backbone.attention_mask.clone(), state, action_mask })
    }

    /// The predicted velocity `[B, T, D]` (f32) at noisy actions `x_t` `[B, T, D]` with per-token
    /// timestep buckets `token_t` `[B, T]` and the DiT's (AdaLN) timestep `dit_t` `[B]`.
    pub fn velocity(&self, x_t: Tensor<B, 3>, token_t: Tensor<B, 2>, dit_t: Tensor<B, 1>, cond: &Condition<B>) -> Result<Tensor<B, 3>> {
        let kv = self.encoder_kv(cond)?;
        self.velocity_kv(x_t, token_t, dit_t, cond, &kv)
    }

    /// The DiT's cross-attention keys and values of `cond`'s VLM states: the same at every flow
    /// step, so the samplers compute them once per chunk and call [`Self::velocity_kv`].
    pub fn encoder_kv(&self, cond: &Condition<B>) -> Result<EncoderKv<B>> {
        if cond.layers.is_empty() {
            return Err(Error::Input("the flow head's condition carries no VLM states to compute the DiT's keys and values from".into()));
        }
        self.model.encoder_kv(match self.settings.conditioning {
            Conditioning::LastLayer => DitEncoder::Shared(&cond.layers[0]),
            Conditioning::Layerwise => DitEncoder::Layerwise(&cond.layers),
        })
    }

    /// [`Self::velocity`] with the encoder's keys and values from [`Self::encoder_kv`].
    pub fn velocity_kv(&self, x_t: Tensor<B, 3>, token_t: Tensor<B, 2>, dit_t: Tensor<B, 1>, cond: &Condition<B>, kv: &EncoderKv<B>) -> Result<Tensor<B, 3>> {
        let [b, t, _] = x_t.dims();
        let w = self.width();
        let device = x_t.device();
        let mut actions = self.action_encoder.forward(x_t, token_t);
        if let Some(pe) = &self.position_embedding {
            let ids = Tensor::<B, 1, Int>::arange(0..t as i64, &device);
            actions = actions + pe.weight.val().select(0, ids).unsqueeze_dim::<3>(0);
        }
        let n_future = self.future_tokens.weight.dims()[0];
        let future = self.future_tokens.weight.val().unsqueeze_dim::<3>(0).expand([b, n_future, w]);
        let mut tokens = vec![future, actions];
        if let (Some(enc), Some(s)) = (&self.state_encoder, &cond.state) {
            tokens.insert(0, enc.forward(s.clone()));
        }
        let seq = Tensor::cat(tokens, 1);
        let out = self.model.forward_kv(seq, kv, dit_t, Some(&cond.mask), self.settings.pre_output)?;
        let len = out.dims()[1];
        let pred = self.action_decoder.forward(out.narrow(1, len - t, t));
        // The Euler steps and the loss add it to f32 actions: back to f32 here, once.
        Ok(starvla_core::nn::in_dtype(pred, DType::F32))
    }

    fn bucket(&self, t: f64) -> f32 {
        (t * self.settings.num_timestep_buckets as f64).floor() as f32
    }

    /// The flow-matching loss on explicit noise `[B, T, D]` and times `t` (one per example): MSE
    /// between the predicted and the true velocity `action - noise`, over real dimensions only.
    /// Padded dimensions are held at zero in the noisy input.
    pub fn loss_at(&self, actions: Tensor<B, 3>, noise: Tensor<B, 3>, t: &[f32], cond: &Condition<B>) -> Result<Tensor<B, 1>> {
        let b = actions.dims()[0];
        if t.len() != b {
            return Err(Error::Input(format!("{} flow times for a batch of {b}", t.len())));
        }
        let tt = Tensor::<B, 1>::from_data(TensorData::new(t.to_vec(), [b]), &actions.device());
        self.loss_at_times(actions, noise, tt, cond)
    }

    /// [`Self::loss_at`] with the times as a device tensor `[B]`: nothing is read back to the host.
    pub fn loss_at_times(&self, actions: Tensor<B, 3>, noise: Tensor<B, 3>, t: Tensor<B, 1>, cond: &Condition<B>) -> Result<Tensor<B, 1>> {
        let kv = self.encoder_kv(cond)?;
        self.loss_at_times_kv(actions, noise, t, cond, &kv)
    }

    /// [`Self::loss_at_times`] with the DiT's keys and values of the VLM states given
    /// ([`Self::encoder_kv`]).
    pub fn loss_at_times_kv(
        &self,
        actions: Tensor<B, 3>,
        noise: Tensor<B, 3>,
        t: Tensor<B, 1>,
        cond: &Condition<B>,
        kv: &EncoderKv<B>,
    ) -> Result<Tensor<B, 1>> {
        let [b, horizon, _] = actions.dims();
        if t.dims()[0] != b {
            return Err(Error::Input(format!("{} flow times for a batch of {b}", t.dims()[0])));
        }
        let mask = cond.action_mask.clone();
        let noise = noise * mask.clone();
        let t3 = t.clone().reshape([b, 1, 1]);
        let x_t = noise.clone() * (t3.clone().neg() + 1.0) + actions.clone() * t3;
        let target = actions - noise;
        let dit_t = t.mul_scalar(self.settings.num_timestep_buckets as f64).floor();
        let token_t = dit_t.clone().reshape([b, 1]).expand([b, horizon]);
        let pred = self.velocity_kv(x_t, token_t, dit_t, cond, kv)?;
        Ok(masked_mean_error(pred, target, mask, true))
    }

    /// Training loss: the batch repeated `repeated_diffusion_steps` times, fresh noise and
    /// `Beta`-distributed times for every copy, both from the backend's seeded RNG.
    pub fn flow_loss(&self, cond: &Condition<B>, actions: &Tensor<B, 3>) -> Result<Tensor<B, 1>> {
        let s = &self.settings;
        let r = s.repeated_diffusion_steps;
        // The keys and values are row-wise projections of the VLM states: projecting the `B`
        // states once and tiling the result is what projecting the tiled states gives, at `1/r`
        // of the cost (GR00T's 8 repeats: 8 cross blocks x 2 products over `8 B x S` rows,
        // forward and backward, were ~45 ms of a 4B step in f32).
        let kv = self.encoder_kv(cond)?.repeat(r);
        let cond = cond.repeat_without_states(r);
        let actions = actions.clone().repeat_dim(0, r);
        let n = actions.dims()[0];
        let device = actions.device();
        let noise = Tensor::random(actions.shape(), Distribution::Normal(0.0, 1.0), &device);
        let t = device_flow_times::<B>(n, s.noise_beta_alpha, s.noise_beta_beta, s.noise_s, &device);
        self.loss_at_times_kv(actions, noise, t, &cond, &kv)
    }

    /// Euler integration from `x0` (noise, `[B, T, D]`) over `num_inference_timesteps` steps at
    /// `t_k = k / N`; padded dimensions stay zero.
    pub fn euler_from(&self, x0: Tensor<B, 3>, cond: &Condition<B>) -> Result<Tensor<B, 3>> {
        let [b, horizon, _] = x0.dims();
        let device = x0.device();
        let n = self.settings.num_inference_timesteps;
        let dt = 1.0 / n as f64;
        let mut x = x0 * cond.action_mask.clone();
        let kv = self.encoder_kv(cond)?;
        for k in 0..n {
            let bucket = self.bucket(k as f64 / n as f64);
            let dit_t = Tensor::<B, 1>::full([b], bucket, &device);
            let token_t = Tensor::<B, 2>::full([b, horizon], bucket, &device);
            let v = self.velocity_kv(x.clone(), token_t, dit_t, cond, &kv)?;
            x = x + v.mul_scalar(dt) * cond.action_mask.clone();
        }
        Ok(x)
    }

    /// Initial noise `[B, T, D]` from the backend's RNG.
    pub fn initial_noise(&self, batch: usize, device: &B::Device) -> Tensor<B, 3> {
        let s = &self.settings;
        Tensor::random([batch, s.action_horizon, s.action_dim], Distribution::Normal(0.0, 1.0), device)
    }
}

impl<B: Backend> ActionHead<B> for FlowMatchingHead<B> {
    fn loss(&self, backbone: &BackboneOutput<B>, batch: &ActionBatch<B>) -> Result<Losses<B>> {
        let cond = self.condition(backbone, batch)?;
        Ok(Losses::action(self.flow_loss(&cond, batch.require_actions()?)?))
    }

    fn sample(&self, backbone: &BackboneOutput<B>, batch: &ActionBatch<B>) -> Result<Tensor<B, 3>> {
        let cond = self.condition(backbone, batch)?;
        let x0 = self.initial_noise(cond.batch(), &self.device());
        self.euler_from(x0, &cond)
    }
}
