//! The Qwen3-VL image processor: `smart_resize` -> bicubic resize -> rescale and normalise ->
//! patches `(grid_t, grid_h, grid_w)` in spatial-merge order, a single frame duplicated to fill
//! the temporal patch.
//!
//! It reproduces transformers 5.5's `Qwen2VLImageProcessorPil`, the processor `AutoProcessor`
//! gives Qwen3-VL where torchvision is not installed: PIL's bicubic resampling of the uint8
//! image (Pillow's fixed-point separable filter, reimplemented here bit for bit), then
//! `x * (1/255)` in f64 cast to f32, then `(x - mean) / std` in f32. The torchvision backend
//! resizes differently (float bicubic with antialias) and is not what we match.

use std::path::Path;

use serde_json::Value;
use starvla_core::resize::{Filter, resize};
use starvla_core::{Error, Result, RgbImage};

use super::config::Family;

/// Image-processor settings (`preprocessor_config.json` or `processor_config.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct ImageProcessorConfig {
    pub patch_size: usize,
    pub temporal_patch_size: usize,
    pub merge_size: usize,
    /// `size.shortest_edge` (a pixel count, despite the name).
    pub min_pixels: usize,
    /// `size.longest_edge` (a pixel count).
    pub max_pixels: usize,
    pub image_mean: [f32; 3],
    pub image_std: [f32; 3],
    pub rescale_factor: f64,
}

impl Default for ImageProcessorConfig {
    /// Qwen3-VL's released settings.
    fn default() -> Self {
        Self {
            patch_size: 16,
            temporal_patch_size: 2,
            merge_size: 2,
            min_pixels: 65536,
            max_pixels: 16777216,
            image_mean: [0.5; 3],
            image_std: [0.5; 3],
            rescale_factor: 1.0 / 255.0,
        }
    }
}

impl ImageProcessorConfig {
    /// The released settings of a family's processor (Qwen2.5-VL: patch 14, CLIP's mean and
    /// std, 56x56 to 3584x3584 pixels).
    // CLIP's mean and std as transformers writes them (`OPENAI_CLIP_MEAN`/`STD`), rounded to f32
    // as its processor rounds them.
    #[allow(clippy::excessive_precision)]
    pub fn for_family(family: Family) -> Self {
        match family {
            // Qwen3.5 ships Qwen3-VL's processor settings.
            Family::Qwen3Vl | Family::Qwen3_5 => Self::default(),
            Family::Qwen2_5Vl => Self {
                patch_size: 14,
                min_pixels: 3136,
                max_pixels: 12845056,
                image_mean: [0.48145466, 0.4578275, 0.40821073],
                image_std: [0.26862954, 0.26130258, 0.27577711],
                ..Self::default()
            },
        }
    }

    /// From the JSON object of an image processor (keys absent keep Qwen3-VL's defaults).
    pub fn from_json(v: &Value, origin: &str) -> Result<Self> {
        Self::from_json_over(Self::default(), v, origin)
    }

    /// From the JSON object of an image processor, keys absent keeping `base`'s values.
    pub fn from_json_over(base: Self, v: &Value, origin: &str) -> Result<Self> {
        let mut c = base;
        let bad = |key: &str| Error::config(origin, key, "has the wrong type");
        let uint = |key: &str, v: &Value| v.as_u64().map(|x| x as usize).ok_or_else(|| bad(key));
        if let Some(x) = v.get("patch_size") {
            c.patch_size = uint("patch_size", x)?;
        }
        if let Some(x) = v.get("temporal_patch_size") {
            c.temporal_patch_size = uint("temporal_patch_size", x)?;
        }
        if let Some(x) = v.get("merge_size") {
            c.merge_size = uint("merge_size", x)?;
        }
        if let Some(size) = v.get("size").filter(|s| !s.is_null()) {
            if let Some(x) = size.get("shortest_edge") {
                c.min_pixels = uint("size.shortest_edge", x)?;
            }
            if let Some(x) = size.get("longest_edge") {
                c.max_pixels = uint("size.longest_edge", x)?;
            }
        }
        if let Some(x) = v.get("min_pixels").filter(|x| !x.is_null()) {
            c.min_pixels = uint("min_pixels", x)?;
        }
        if let Some(x) = v.get("max_pixels").filter(|x| !x.is_null()) {
            c.max_pixels = uint("max_pixels", x)?;
        }
        let triple = |key: &str, x: &Value| -> Result<[f32; 3]> {
            let a = x.as_array().filter(|a| a.len() == 3).ok_or_else(|| bad(key))?;
            let mut out = [0f32; 3];
            for (o, v) in out.iter_mut().zip(a) {
                *o = v.as_f64().ok_or_else(|| bad(key))? as f32;
            }
            Ok(out)
        };
        if let Some(x) = v.get("image_mean") {
            c.image_mean = triple("image_mean", x)?;
        }
        if let Some(x) = v.get("image_std") {
            c.image_std = triple("image_std", x)?;
        }
        if let Some(x) = v.get("rescale_factor") {
            c.rescale_factor = x.as_f64().ok_or_else(|| bad("rescale_factor"))?;
        }
        Ok(c)
    }

    /// From a snapshot: `preprocessor_config.json` (transformers 4.x) or the `image_processor`
    /// entry of `processor_config.json` (5.x); Qwen3-VL's defaults when neither exists.
    pub fn from_dir(dir: &Path) -> Result<Self> {
        Self::from_dir_for(dir, Family::Qwen3Vl)
    }

    /// [`Self::from_dir`] with `family`'s released settings for what the snapshot leaves out.
    pub fn from_dir_for(dir: &Path, family: Family) -> Result<Self> {
        let read = |name: &str| -> Result<Option<(Value, String)>> {
            let p = dir.join(name);
            if !p.exists() {
                return Ok(None);
            }
            let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
            let v = serde_json::from_str(&text).map_err(|e| Error::Parse { file: p.display().to_string(), message: e.to_string() })?;
            Ok(Some((v, p.display().to_string())))
        };
        let base = Self::for_family(family);
        if let Some((v, origin)) = read("preprocessor_config.json")? {
            return Self::from_json_over(base, &v, &origin);
        }
        if let Some((v, origin)) = read("processor_config.json")? {
            let ip = v.get("image_processor").unwrap_or(&v);
            return Self::from_json_over(base, ip, &origin);
        }
        Ok(base)
    }

    /// `patch_size * merge_size`.
    pub fn factor(&self) -> usize {
        self.patch_size * self.merge_size
    }
}

/// Python's `round` (half to even) of a non-negative float.
fn round_half_even(x: f64) -> f64 {
    let r = x.round();
    if (x - x.trunc()).abs() == 0.5 { 2.0 * (x / 2.0).round() } else { r }
}

/// transformers' `smart_resize`: `(height, width)` divisible by `factor`, pixel count within
/// `[min_pixels, max_pixels]`, aspect ratio kept as closely as possible. Rounds half to even as
/// Python does (80 px at factor 32 becomes 64).
pub fn smart_resize(height: usize, width: usize, factor: usize, min_pixels: usize, max_pixels: usize) -> Result<(usize, usize)> {
    let (h, w, f) = (height as f64, width as f64, factor as f64);
    if h.max(w) / h.min(w) > 200.0 {
        return Err(Error::Input(format!("absolute aspect ratio must be smaller than 200, got {}", h.max(w) / h.min(w))));
    }
    let mut h_bar = round_half_even(h / f) * f;
    let mut w_bar = round_half_even(w / f) * f;
    if h_bar * w_bar > max_pixels as f64 {
        let beta = ((h * w) / max_pixels as f64).sqrt();
        h_bar = f.max((h / beta / f).floor() * f);
        w_bar = f.max((w / beta / f).floor() * f);
    } else if h_bar * w_bar < min_pixels as f64 {
        let beta = (min_pixels as f64 / (h * w)).sqrt();
        h_bar = (h * beta / f).ceil() * f;
        w_bar = (w * beta / f).ceil() * f;
    }
    Ok((h_bar as usize, w_bar as usize))
}

/// One processed image.
#[derive(Debug, Clone)]
pub struct ProcessedImage {
    /// `[grid_t * grid_h * grid_w, 3 * temporal_patch_size * patch_size^2]`, row-major.
    pub patches: Vec<f32>,
    /// `(grid_t, grid_h, grid_w)` in patches.
    pub grid_thw: [usize; 3],
}

impl ProcessedImage {
    /// LLM tokens this image becomes.
    pub fn num_tokens(&self, merge_size: usize) -> usize {
        self.grid_thw.iter().product::<usize>() / (merge_size * merge_size)
    }

    /// Values per patch row.
    pub fn row_len(&self) -> usize {
        self.patches.len() / self.grid_thw.iter().product::<usize>()
    }
}

/// The image processor.
#[derive(Debug, Clone, Default)]
pub struct ImageProcessor {
    pub config: ImageProcessorConfig,
}

impl ImageProcessor {
    pub fn new(config: ImageProcessorConfig) -> Self {
        Self { config }
    }

    /// Resize, normalise and patchify one image (HF's `pixel_values` rows and `image_grid_thw`).
    pub fn process(&self, img: &RgbImage) -> Result<ProcessedImage> {
        let c = &self.config;
        let (h, w) = smart_resize(img.height(), img.width(), c.factor(), c.min_pixels, c.max_pixels)?;
        let resized = resize(img, w, h, Filter::Bicubic);
        let bytes = resized.as_bytes();
        // Channel-first f32 planes. A byte has 256 values: each channel's normalised value of each
        // is computed once (the same operations per value as HF's rescale then normalise).
        let table: [[f32; 256]; 3] =
            std::array::from_fn(|ch| std::array::from_fn(|v| ((v as f64 * c.rescale_factor) as f32 - c.image_mean[ch]) / c.image_std[ch]));
        let mut planes = vec![0f32; 3 * h * w];
        let (r, rest) = planes.split_at_mut(h * w);
        let (g, b) = rest.split_at_mut(h * w);
        for (((px, r), g), b) in bytes.chunks_exact(3).zip(r).zip(g).zip(b) {
            *r = table[0][px[0] as usize];
            *g = table[1][px[1] as usize];
            *b = table[2][px[2] as usize];
        }
        let (p, m, tp) = (c.patch_size, c.merge_size, c.temporal_patch_size);
        let (gh, gw) = (h / p, w / p);
        let row_len = 3 * tp * p * p;
        let mut patches = Vec::with_capacity(gh * gw * row_len);
        // Rows in (block row, block col, row in block, col in block) order, columns in
        // (channel, frame, y, x) order; the single frame repeats for every temporal slot.
        for bh in 0..gh / m {
            for bw in 0..gw / m {
                for mh in 0..m {
                    for mw in 0..m {
                        let (r, col) = (bh * m + mh, bw * m + mw);
                        for ch in 0..3 {
                            for _t in 0..tp {
                                for py in 0..p {
                                    let y = r * p + py;
                                    let start = ch * h * w + y * w + col * p;
                                    patches.extend_from_slice(&planes[start..start + p]);
                                }
                            }
                        }
                    }
                }
            }
        }
        Ok(ProcessedImage { patches, grid_thw: [1, gh, gw] })
    }

    /// [`Self::process`] for every image, in order, on up to one thread per core: a robot's
    /// request carries several camera views, and each is independent work.
    pub fn process_all(&self, images: &[&RgbImage]) -> Result<Vec<ProcessedImage>> {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(images.len());
        if threads <= 1 {
            return images.iter().map(|i| self.process(i)).collect();
        }
        let per = images.len().div_ceil(threads);
        std::thread::scope(|scope| {
            let parts: Vec<_> =
                images.chunks(per).map(|chunk| scope.spawn(move || chunk.iter().map(|i| self.process(i)).collect::<Result<Vec<_>>>())).collect();
            let mut out = Vec::with_capacity(images.len());
            for part in parts {
                out.extend(part.join().map_err(|_| Error::Input("an image-processing thread panicked".into()))??);
            }
            Ok(out)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smart_resize_rounds_half_to_even() {
        // 80 / 32 = 2.5 -> 2 (Python's round), so 64, not 96.
        assert_eq!(smart_resize(80, 64, 32, 1, 1 << 30).unwrap(), (64, 64));
        assert_eq!(smart_resize(112, 64, 32, 1, 1 << 30).unwrap(), (128, 64)); // 3.5 -> 4
        // Qwen3-VL defaults upscale 224 -> 256.
        assert_eq!(smart_resize(224, 224, 32, 65536, 16777216).unwrap(), (256, 256));
    }
}
