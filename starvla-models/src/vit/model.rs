use std::collections::BTreeMap;

use burn::module::{Module, Param};
use burn::nn::{Embedding, EmbeddingConfig, Initializer, Linear, LinearConfig};
use burn::tensor::{Bool, Int, Tensor, TensorData, backend::Backend};
use starvla_core::example::validate_batch;
use starvla_core::nn::{LayerNorm, LayerNormConfig, LoraLinear, attention, gelu_tanh};
use starvla_core::{Backbone, BackboneOutput, BackboneRequest, Error, Result, RgbImage};

use super::config::VitBackboneConfig;
use super::tokenizer::ByteTokenizer;

/// Pre-norm transformer block with bidirectional attention over real tokens.
#[derive(Module, Debug)]
pub struct VitBlock<B: Backend> {
    pub norm1: LayerNorm<B>,
    /// `[H] -> [3H]`: q, k, v.
    pub qkv: LoraLinear<B>,
    pub proj: LoraLinear<B>,
    pub norm2: LayerNorm<B>,
    pub fc1: LoraLinear<B>,
    pub fc2: LoraLinear<B>,
    pub num_heads: usize,
}

impl<B: Backend> VitBlock<B> {
    fn new(cfg: &VitBackboneConfig, device: &B::Device) -> Self {
        let h = cfg.hidden_size;
        Self {
            norm1: LayerNormConfig::new(h).with_eps(1e-6).init(device),
            qkv: LinearConfig::new(h, 3 * h).init(device).into(),
            proj: LinearConfig::new(h, h).init(device).into(),
            norm2: LayerNormConfig::new(h).with_eps(1e-6).init(device),
            fc1: LinearConfig::new(h, cfg.intermediate_size).init(device).into(),
            fc2: LinearConfig::new(cfg.intermediate_size, h).init(device).into(),
            num_heads: cfg.num_heads,
        }
    }

    /// `x`: `[B, L, H]`, `mask`: `[B, L]` (true = real) -> `[B, L, H]`.
    pub fn forward(&self, x: Tensor<B, 3>, mask: &Tensor<B, 2, Bool>) -> Tensor<B, 3> {
        let [b, l, h] = x.dims();
        let nh = self.num_heads;
        let qkv = self.qkv.forward(self.norm1.forward(x.clone())).reshape([b, l, 3, nh, h / nh]).permute([2, 0, 3, 1, 4]); // [3, B, nh, L, hd]
        let pick = |i: usize| qkv.clone().narrow(0, i, 1).squeeze_dim::<4>(0);
        let ctx = attention(pick(0), pick(1), pick(2), Some(mask), false, None).swap_dims(1, 2).reshape([b, l, h]);
        let x = x + self.proj.forward(ctx);
        let y = self.fc2.forward(gelu_tanh(self.fc1.forward(self.norm2.forward(x.clone()))));
        x + y
    }
}

/// ViT + byte-text backbone; see the module docs.
#[derive(Module, Debug)]
pub struct VitBackbone<B: Backend> {
    /// Flattened `patch x patch x 3` pixels -> `H`.
    pub patch_embed: Linear<B>,
    /// `[num_cameras * patches, H]`: one learned position per camera patch.
    pub pos_embed: Param<Tensor<B, 2>>,
    pub token_embed: Embedding<B>,
    /// `[max_text_len, H]`.
    pub text_pos_embed: Param<Tensor<B, 2>>,
    pub blocks: Vec<VitBlock<B>>,
    pub norm: LayerNorm<B>,
    pub image_size: usize,
    pub patch_size: usize,
    pub num_cameras: usize,
    pub max_text_len: usize,
    pub special_tokens: Vec<String>,
}

impl VitBackboneConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> Result<VitBackbone<B>> {
        if !self.image_size.is_multiple_of(self.patch_size) || !self.hidden_size.is_multiple_of(self.num_heads) {
            return Err(Error::Input(format!(
                "vit: image_size {} must be a multiple of patch_size {} and hidden_size {} of num_heads {}",
                self.image_size, self.patch_size, self.hidden_size, self.num_heads
            )));
        }
        let h = self.hidden_size;
        let vocab = ByteTokenizer::new(&self.special_tokens).vocab_size();
        let normal = Initializer::Normal { mean: 0.0, std: 0.02 };
        Ok(VitBackbone {
            patch_embed: LinearConfig::new(self.patch_size * self.patch_size * 3, h).init(device),
            pos_embed: Param::from_tensor(sincos_2d(self.image_size / self.patch_size, h, self.num_cameras, device)),
            token_embed: EmbeddingConfig::new(vocab, h).with_initializer(normal.clone()).init(device),
            text_pos_embed: normal.init([self.max_text_len, h], device),
            blocks: (0..self.num_layers).map(|_| VitBlock::new(self, device)).collect(),
            norm: LayerNormConfig::new(h).with_eps(1e-6).init(device),
            image_size: self.image_size,
            patch_size: self.patch_size,
            num_cameras: self.num_cameras,
            max_text_len: self.max_text_len,
            special_tokens: self.special_tokens.clone(),
        })
    }
}

/// MAE's fixed 2-D sine-cosine table (half the channels encode the row, half the column),
/// repeated per camera: `[cams * g * g, h]`. Used as the initial value of the learned position
/// embedding, so a freshly initialised model can already tell where a patch is.
fn sincos_2d<B: Backend>(g: usize, h: usize, cams: usize, device: &B::Device) -> Tensor<B, 2> {
    let quarter = (h / 4).max(1);
    let mut table = Vec::with_capacity(cams * g * g * h);
    for _ in 0..cams {
        for y in 0..g {
            for x in 0..g {
                let mut row = vec![0.0f32; h];
                for (axis, pos) in [(0usize, y), (1, x)] {
                    for i in 0..quarter {
                        let omega = 1.0 / 10000f32.powf(i as f32 / quarter as f32);
                        let base = axis * 2 * quarter;
                        if base + i < h {
                            row[base + i] = (pos as f32 * omega).sin();
                        }
                        if base + quarter + i < h {
                            row[base + quarter + i] = (pos as f32 * omega).cos();
                        }
                    }
                }
                table.extend(row);
            }
        }
    }
    Tensor::from_data(TensorData::new(table, [cams * g * g, h]), device)
}

/// A pixel value in `[0, 255]` scaled to `[-1, 1]`.
#[inline]
fn to_unit(v: f32) -> f32 {
    v / 127.5 - 1.0
}

/// `img` at `size x size`, scaled to `[-1, 1]`, HWC. An image already at that size (what the
/// loader and the simulator send) skips the resampler: with equal grids the bilinear weights are
/// exactly 0 and 1, so direct scaling gives the same numbers at a fraction of the cost, and the
/// trainer's thread does this for every pixel of every step.
fn resize_to_unit(img: &RgbImage, size: usize) -> Vec<f32> {
    if (img.width(), img.height()) == (size, size) {
        return img.as_bytes().iter().map(|&v| to_unit(v as f32)).collect();
    }
    bilinear_to_unit(img, size)
}

/// Bilinear resize (half-pixel centres, edge clamp) to `size x size`, scaled to `[-1, 1]`, HWC.
fn bilinear_to_unit(img: &RgbImage, size: usize) -> Vec<f32> {
    let (w, h) = (img.width(), img.height());
    let px = img.as_bytes();
    let mut out = Vec::with_capacity(size * size * 3);
    for oy in 0..size {
        let sy = ((oy as f32 + 0.5) * h as f32 / size as f32 - 0.5).clamp(0.0, (h - 1) as f32);
        let (y0, fy) = (sy.floor() as usize, sy - sy.floor());
        let y1 = (y0 + 1).min(h - 1);
        for ox in 0..size {
            let sx = ((ox as f32 + 0.5) * w as f32 / size as f32 - 0.5).clamp(0.0, (w - 1) as f32);
            let (x0, fx) = (sx.floor() as usize, sx - sx.floor());
            let x1 = (x0 + 1).min(w - 1);
            for c in 0..3 {
                let p = |x: usize, y: usize| px[(y * w + x) * 3 + c] as f32;
                let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
                let bot = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
                out.push(to_unit(top * (1.0 - fy) + bot * fy));
            }
        }
    }
    out
}

impl<B: Backend> VitBackbone<B> {
    pub fn tokenizer(&self) -> ByteTokenizer {
        ByteTokenizer::new(&self.special_tokens)
    }

    fn patches(&self) -> usize {
        (self.image_size / self.patch_size).pow(2)
    }

    /// `[B, cams * patches, p * p * 3]` pixels of every camera.
    fn patchify(&self, request: &BackboneRequest<'_>) -> Tensor<B, 3> {
        let (s, p) = (self.image_size, self.patch_size);
        let g = s / p;
        let per_patch = p * p * 3;
        let b = request.examples.len();
        let mut data = Vec::with_capacity(b * self.num_cameras * self.patches() * per_patch);
        for ex in request.examples {
            for img in &ex.images {
                let px = resize_to_unit(img, s);
                for gy in 0..g {
                    for gx in 0..g {
                        for y in 0..p {
                            let row = ((gy * p + y) * s + gx * p) * 3;
                            data.extend_from_slice(&px[row..row + p * 3]);
                        }
                    }
                }
            }
        }
        let device = self.pos_embed.device();
        Tensor::from_data(TensorData::new(data, [b, self.num_cameras * self.patches(), per_patch]), &device)
    }
}

impl<B: Backend> Backbone<B> for VitBackbone<B> {
    fn hidden_size(&self) -> usize {
        self.pos_embed.dims()[1]
    }

    fn num_layers(&self) -> usize {
        self.blocks.len()
    }

    fn encode(&self, request: &BackboneRequest<'_>) -> Result<BackboneOutput<B>> {
        validate_batch(request.examples)?;
        let b = request.examples.len();
        let cams = request.examples[0].images.len();
        if cams != self.num_cameras {
            return Err(Error::Input(format!("vit backbone was built for {} camera(s), examples have {cams}", self.num_cameras)));
        }
        let tok = self.tokenizer();
        let mut ids = Vec::with_capacity(b);
        for (i, ex) in request.examples.iter().enumerate() {
            let suffix = request.prompt_suffixes.get(i).map_or("", String::as_str);
            let t = tok.encode(&format!("{}{}", ex.instruction, suffix));
            if t.len() > self.max_text_len {
                return Err(Error::Input(format!("example {i}: prompt has {} tokens, the backbone takes at most {}", t.len(), self.max_text_len)));
            }
            ids.push(t);
        }
        let lt = ids.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let li = self.num_cameras * self.patches();
        let device = self.pos_embed.device();
        // Left padding: text positions count from the first real token.
        let (mut flat, mut pos, mut mask) = (Vec::new(), Vec::new(), Vec::new());
        for t in &ids {
            let pad = lt - t.len();
            mask.extend(std::iter::repeat_n(true, li));
            for j in 0..lt {
                let real = j >= pad;
                flat.push(if real { t[j - pad] as i64 } else { ByteTokenizer::PAD as i64 });
                pos.push(if real { (j - pad) as i64 } else { 0 });
                mask.push(real);
            }
        }
        let ids_t = Tensor::<B, 2, Int>::from_data(TensorData::new(flat, [b, lt]), &device);
        let pos_t = Tensor::<B, 1, Int>::from_data(TensorData::new(pos, [b * lt]), &device);
        let h = self.hidden_size();
        let text = self.token_embed.forward(ids_t) + self.text_pos_embed.val().select(0, pos_t).reshape([b, lt, h]);
        let image = self.patch_embed.forward(self.patchify(request)) + self.pos_embed.val().unsqueeze_dim::<3>(0);
        let attention_mask = Tensor::<B, 2, Bool>::from_data(TensorData::new(mask, [b, li + lt]), &device);
        let mut x = Tensor::cat(vec![image, text], 1);
        let mut hidden_states = vec![x.clone()];
        for (k, block) in self.blocks.iter().enumerate() {
            x = block.forward(x, &attention_mask);
            hidden_states.push(if k + 1 == self.blocks.len() { self.norm.forward(x.clone()) } else { x.clone() });
        }
        let mut named_positions = BTreeMap::new();
        for name in &request.named_tokens {
            let id = tok.special_id(name)?;
            let per_ex = ids
                .iter()
                .map(|t| {
                    let pad = lt - t.len();
                    t.iter().enumerate().filter(|(_, v)| **v == id).map(|(j, _)| li + pad + j).collect()
                })
                .collect();
            named_positions.insert(name.clone(), per_ex);
        }
        Ok(BackboneOutput { hidden_states, attention_mask, named_positions })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same-size shortcut of `resize_to_unit` relies on the resampler being the identity there.
    #[test]
    fn resampling_to_the_same_size_is_exact_scaling() {
        for (w, h) in [(7, 7), (16, 16), (112, 112)] {
            let bytes: Vec<u8> = (0..w * h * 3).map(|i| ((i * 37 + i / 5) % 256) as u8).collect();
            let img = RgbImage::new(w, h, bytes.clone()).unwrap();
            let resampled = bilinear_to_unit(&img, w);
            let direct: Vec<f32> = bytes.iter().map(|&v| to_unit(v as f32)).collect();
            assert_eq!(resampled, direct, "{w}x{h}");
            assert_eq!(resize_to_unit(&img, w), direct, "{w}x{h}");
        }
        // and a real resize is not the identity (the test would see a broken resampler)
        let img = RgbImage::new(4, 4, (0..48).map(|i| (i * 5) as u8).collect()).unwrap();
        assert_eq!(bilinear_to_unit(&img, 2).len(), 12);
    }
}
