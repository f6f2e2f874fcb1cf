//! The vision tower of a Qwen-VL model: Qwen3-VL's or Qwen2.5-VL's, one module under
//! `model.visual` (an enum variant adds nothing to the parameter paths), with the steps the
//! forward pass and the recomputing trainer both walk: a plan of the batch's images, the stem,
//! each block, the deepstack mergers, the final merger.

use burn::module::Module;
use burn::tensor::{Tensor, backend::Backend};

use super::config::{Family, Qwen3VlConfig};
use super::vision::{VisionModel, VisionModelConfig, VisionOutput, patch_lengths};
use crate::qwen2_5_vl::vision::{Qwen2_5VisionModel, Qwen2_5VisionModelConfig, WindowedInputs};

/// HF's `model.visual` of either family (one per model, so the variants' sizes do not matter).
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum VisionTower<B: Backend> {
    /// `Qwen3VLVisionModel`: LayerNorm blocks over whole images, learned positions, deepstack.
    Qwen3(VisionModel<B>),
    /// `Qwen2_5_VisionTransformerPretrainedModel`: RMSNorm/SwiGLU blocks, window attention.
    Qwen2_5(Qwen2_5VisionModel<B>),
}

/// What every block of one pass over a batch of images shares.
#[derive(Debug, Clone)]
pub enum VisionPlan<B: Backend> {
    /// Rotary tables `[N, head_dim]` and patches per image.
    Qwen3 {
        cos: Tensor<B, 2>,
        sin: Tensor<B, 2>,
        lengths: Vec<usize>,
        grids: Vec<[usize; 3]>,
    },
    Qwen2_5(WindowedInputs<B>),
}

impl<B: Backend> VisionTower<B> {
    /// The randomly initialised tower of `config`'s family.
    pub fn init(config: &Qwen3VlConfig, device: &B::Device) -> Self {
        match config.family {
            // Qwen3.5's tower is Qwen3-VL's with no deepstack levels (its config has none).
            Family::Qwen3Vl | Family::Qwen3_5 => VisionTower::Qwen3(VisionModelConfig::from_hf(&config.vision_config).init(device)),
            Family::Qwen2_5Vl => VisionTower::Qwen2_5(Qwen2_5VisionModelConfig::from_hf(&config.vision_config).init(device)),
        }
    }

    /// The plan of a batch of images of `grids` (`(t, h, w)` patches each).
    pub fn plan(&self, grids: &[[usize; 3]], device: &B::Device) -> VisionPlan<B> {
        match self {
            VisionTower::Qwen3(m) => {
                let (cos, sin) = m.rotary_tables(grids, device);
                VisionPlan::Qwen3 { cos, sin, lengths: patch_lengths(grids), grids: grids.to_vec() }
            }
            VisionTower::Qwen2_5(m) => VisionPlan::Qwen2_5(m.windowed_inputs(grids, device)),
        }
    }

    /// Processor patches `[N, C*T*P*P]` -> the first block's input `[N, E]`.
    pub fn stem(&self, patches: Tensor<B, 2>, plan: &VisionPlan<B>) -> Tensor<B, 2> {
        match (self, plan) {
            (VisionTower::Qwen3(m), VisionPlan::Qwen3 { grids, .. }) => m.stem(patches, grids),
            (VisionTower::Qwen2_5(m), VisionPlan::Qwen2_5(w)) => m.stem(patches, w),
            _ => unreachable!("a plan is made by the tower that uses it"),
        }
    }

    /// The patch embedding (both families have one, under `model.visual.patch_embed`).
    pub fn patch_embed(&self) -> &super::vision::PatchEmbed<B> {
        match self {
            VisionTower::Qwen3(m) => &m.patch_embed,
            VisionTower::Qwen2_5(m) => &m.patch_embed,
        }
    }

    pub fn num_blocks(&self) -> usize {
        match self {
            VisionTower::Qwen3(m) => m.blocks.len(),
            VisionTower::Qwen2_5(m) => m.blocks.len(),
        }
    }

    /// Block `i`: `[N, E]` -> `[N, E]`.
    pub fn block(&self, i: usize, x: Tensor<B, 2>, plan: &VisionPlan<B>) -> Tensor<B, 2> {
        match (self, plan) {
            (VisionTower::Qwen3(m), VisionPlan::Qwen3 { cos, sin, lengths, .. }) => m.blocks[i].forward(x, cos, sin, lengths),
            (VisionTower::Qwen2_5(m), VisionPlan::Qwen2_5(w)) => m.block(i, x, w),
            _ => unreachable!("a plan is made by the tower that uses it"),
        }
    }

    /// The deepstack level taken after block `i`, if any (Qwen3-VL only).
    pub fn deepstack_level(&self, i: usize) -> Option<usize> {
        match self {
            VisionTower::Qwen3(m) => m.deepstack_level(i),
            VisionTower::Qwen2_5(_) => None,
        }
    }

    /// Deepstack merger `level` on a block's output: `[tokens, out_hidden_size]`.
    pub fn deepstack(&self, level: usize, x: Tensor<B, 2>) -> Tensor<B, 2> {
        match self {
            VisionTower::Qwen3(m) => m.deepstack_merger_list[level].forward(x),
            VisionTower::Qwen2_5(_) => unreachable!("Qwen2.5-VL has no deepstack levels"),
        }
    }

    /// The final merger on the last block's output: one row per LLM image token, images in order.
    pub fn merge(&self, x: Tensor<B, 2>, plan: &VisionPlan<B>) -> Tensor<B, 2> {
        match (self, plan) {
            (VisionTower::Qwen3(m), VisionPlan::Qwen3 { .. }) => m.merger.forward(x),
            (VisionTower::Qwen2_5(m), VisionPlan::Qwen2_5(w)) => m.merge(x, w),
            _ => unreachable!("a plan is made by the tower that uses it"),
        }
    }

    /// `patches`: `[N, C*T*P*P]` from the processor; `grids`: `(t, h, w)` per image in patches.
    pub fn forward(&self, patches: Tensor<B, 2>, grids: &[[usize; 3]]) -> VisionOutput<B> {
        match self {
            VisionTower::Qwen3(m) => m.forward(patches, grids),
            VisionTower::Qwen2_5(m) => VisionOutput { embeds: m.forward(patches, grids), deepstack: Vec::new() },
        }
    }
}

impl<AB: burn::tensor::backend::AutodiffBackend> VisionTower<AB> {
    /// Whether a parameter of the stem (patch embedding, position table) trains.
    pub fn stem_trains(&self) -> bool {
        use starvla_core::recompute::trains_any;
        match self {
            VisionTower::Qwen3(m) => trains_any::<AB, _>(&m.patch_embed) || trains_any::<AB, _>(&m.pos_embed),
            VisionTower::Qwen2_5(m) => trains_any::<AB, _>(&m.patch_embed),
        }
    }
}
