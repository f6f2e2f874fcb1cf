//! VLM co-training data: LLaVA-style json (`image` or `images`, `conversations` of
//! `{"from": "human"|"gpt", "value"}`) with image files beside it, rendered through Qwen's chat
//! template (ChatML) into text segments that say which spans carry the loss.
//!
//! As in Qwen-VL's fine-tuning code, the loss covers each assistant turn's content and its
//! closing `<|im_end|>\n`; the `<|im_start|>assistant\n` header, system and user turns are masked.
//! `<image>` in a user turn becomes `<|vision_start|><|image_pad|><|vision_end|>` (the backbone's
//! processor expands `<|image_pad|>` to the image's visual tokens). Tokenising the segments one by
//! one (ChatML special tokens never merge across segment borders) gives ids and labels.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use starvla_core::{Conversation, Error, Result};

/// The placeholder the processor expands per image.
pub const IMAGE_TOKENS: &str = "<|vision_start|><|image_pad|><|vision_end|>";

/// One text span of the rendered conversation (starvla-core's, the one conversation type).
pub use starvla_core::conversation::Segment;

/// One LLaVA record, rendered; [`VlmSample::load`] makes it the [`Conversation`] a framework
/// trains on.
#[derive(Debug, Clone, PartialEq)]
pub struct VlmSample {
    /// Image files, in `<image>` order.
    pub images: Vec<PathBuf>,
    pub segments: Vec<Segment>,
}

impl VlmSample {
    /// The whole prompt text.
    pub fn text(&self) -> String {
        self.segments.iter().map(|s| s.text.as_str()).collect()
    }

    /// Byte ranges of the loss spans in [`VlmSample::text`].
    pub fn loss_spans(&self) -> Vec<std::ops::Range<usize>> {
        let mut pos = 0;
        let mut out = Vec::new();
        for s in &self.segments {
            if s.loss {
                out.push(pos..pos + s.text.len());
            }
            pos += s.text.len();
        }
        out
    }

    /// Reads and decodes the images (PNG or JPEG); errors name the file.
    pub fn load_images(&self) -> Result<Vec<starvla_core::RgbImage>> {
        self.images
            .iter()
            .map(|p| {
                let bytes = std::fs::read(p).map_err(|e| Error::io(p, e))?;
                crate::image::decode(&bytes).map_err(|m| Error::Parse { file: p.display().to_string(), message: m })
            })
            .collect()
    }

    /// The conversation with its images read: what `Framework::vlm_loss` takes.
    pub fn load(&self) -> Result<Conversation> {
        Ok(Conversation { images: self.load_images()?, segments: self.segments.clone() })
    }

    /// Labels for token ids produced per segment: `-100` outside the loss spans.
    pub fn labels(&self, ids_per_segment: &[Vec<u32>]) -> Result<(Vec<u32>, Vec<i64>)> {
        if ids_per_segment.len() != self.segments.len() {
            return Err(Error::Input(format!("{} token lists for {} segments", ids_per_segment.len(), self.segments.len())));
        }
        let mut ids = Vec::new();
        let mut labels = Vec::new();
        for (s, t) in self.segments.iter().zip(ids_per_segment) {
            ids.extend_from_slice(t);
            labels.extend(t.iter().map(|&i| if s.loss { i as i64 } else { -100 }));
        }
        Ok((ids, labels))
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum OneOrMany {
    One(String),
    Many(Vec<String>),
}

#[derive(Deserialize)]
struct Turn {
    from: String,
    value: String,
}

#[derive(Deserialize)]
struct Record {
    #[serde(default)]
    image: Option<OneOrMany>,
    #[serde(default)]
    images: Option<OneOrMany>,
    conversations: Vec<Turn>,
}

/// Renders one record through ChatML; `system` is prepended as a system turn when given (Qwen2.5-VL's
/// template uses "You are a helpful assistant."; Qwen3-VL's none).
fn render(rec: Record, image_root: &Path, system: Option<&str>, what: &str) -> Result<VlmSample> {
    let images: Vec<PathBuf> = match rec.images.or(rec.image) {
        None => vec![],
        Some(OneOrMany::One(s)) => vec![image_root.join(s)],
        Some(OneOrMany::Many(v)) => v.into_iter().map(|s| image_root.join(s)).collect(),
    };
    let mut segs = Vec::new();
    let mut push = |text: String, loss: bool| segs.push(Segment { text, loss });
    if let Some(s) = system {
        push(format!("<|im_start|>system\n{s}<|im_end|>\n"), false);
    }
    let mut placeholders = 0;
    for (i, t) in rec.conversations.iter().enumerate() {
        match t.from.as_str() {
            "human" | "user" => {
                placeholders += t.value.matches("<image>").count();
                push(format!("<|im_start|>user\n{}<|im_end|>\n", t.value.replace("<image>", IMAGE_TOKENS)), false);
            }
            "gpt" | "assistant" => {
                push("<|im_start|>assistant\n".into(), false);
                push(format!("{}<|im_end|>\n", t.value), true);
            }
            "system" => push(format!("<|im_start|>system\n{}<|im_end|>\n", t.value), false),
            other => return Err(Error::Input(format!("{what}: conversations[{i}].from `{other}` is not human/gpt/system"))),
        }
    }
    if placeholders != images.len() {
        return Err(Error::Input(format!("{what}: {placeholders} <image> placeholders for {} images", images.len())));
    }
    Ok(VlmSample { images, segments: segs })
}

/// Reads a LLaVA json file (a list of records); image paths are relative to `image_root`.
pub fn load_llava_json(path: &Path, image_root: &Path, system: Option<&str>) -> Result<Vec<VlmSample>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let recs: Vec<Record> = serde_json::from_str(&text).map_err(|e| Error::Parse { file: path.display().to_string(), message: e.to_string() })?;
    recs.into_iter().enumerate().map(|(i, r)| render(r, image_root, system, &format!("{} record {i}", path.display()))).collect()
}

/// The samples of `datasets.vlm_data` (`dataformat: llava_json`): each comma-separated name of
/// `dataset_use` is `<data_root_dir>/<name>.json` (or `<name>` itself when it ends in `.json`),
/// with image paths relative to the json file's directory.
pub fn vlm_samples(cfg: &starvla_core::config::VlmDataConfig, system: Option<&str>) -> Result<Vec<VlmSample>> {
    if let Some(f) = cfg.dataformat.as_deref()
        && f != "llava_json"
    {
        return Err(Error::config("config", "datasets.vlm_data.dataformat", format!("`{f}`: only llava_json is supported")));
    }
    let root = PathBuf::from(cfg.data_root_dir.clone().unwrap_or_default());
    let mut out = Vec::new();
    for name in cfg.dataset_use.split(',').map(str::trim).filter(|n| !n.is_empty()) {
        let path = if name.ends_with(".json") { root.join(name) } else { root.join(format!("{name}.json")) };
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        out.extend(load_llava_json(&path, &dir, system)?);
    }
    if out.is_empty() {
        return Err(Error::config("config", "datasets.vlm_data.dataset_use", "names no dataset"));
    }
    Ok(out)
}
