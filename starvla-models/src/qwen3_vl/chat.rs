//! Prompt building: the snapshot's chat template for StarVLA's one user turn (images first,
//! then text, then the generation prompt), image placeholders expanded to one `<|image_pad|>`
//! per LLM token, tokenised with the snapshot's `tokenizer.json` through the `tokenizers` crate.
//!
//! The template is the snapshot's own (`chat_template.jinja`, `chat_template.json` or
//! `tokenizer_config.json`), rendered with minijinja configured as transformers configures
//! Jinja (`trim_blocks`, `lstrip_blocks`, Python string methods, `raise_exception`), with the
//! messages HF's processor receives: `[{"role": "user", "content": [{"type": "image"}, ...,
//! {"type": "text", "text": ...}]}]` and `add_generation_prompt=True`. Without a template, the
//! branch of Qwen3-VL's template this case takes is built in ([`user_prompt`]):
//! `<|im_start|>user\n` + `<|vision_start|><|image_pad|><|vision_end|>` per image + text +
//! `<|im_end|>\n<|im_start|>assistant\n`.

use std::path::Path;

use starvla_core::{Error, Result};
use tokenizers::Tokenizer;

pub const IM_START: &str = "<|im_start|>";
pub const IM_END: &str = "<|im_end|>";
pub const VISION_START: &str = "<|vision_start|>";
pub const VISION_END: &str = "<|vision_end|>";
pub const IMAGE_PAD: &str = "<|image_pad|>";
pub const PAD: &str = "<|endoftext|>";

/// The chat-templated prompt of one user turn with `num_images` images before `text`.
pub fn user_prompt(num_images: usize, text: &str) -> String {
    let mut s = format!("{IM_START}user\n");
    for _ in 0..num_images {
        s.push_str(VISION_START);
        s.push_str(IMAGE_PAD);
        s.push_str(VISION_END);
    }
    s.push_str(text);
    s.push_str(IM_END);
    s.push('\n');
    s.push_str(IM_START);
    s.push_str("assistant\n");
    s
}

/// A chat template as transformers renders it.
#[derive(Debug, Clone)]
pub struct ChatTemplate {
    /// Jinja source; `None` uses [`user_prompt`].
    pub source: Option<String>,
    /// Where it came from (for errors).
    pub origin: String,
}

impl ChatTemplate {
    /// The built-in Qwen3-VL user-turn prompt.
    pub fn builtin() -> Self {
        Self { source: None, origin: "built-in Qwen3-VL template".into() }
    }

    /// A template given as Jinja source.
    pub fn from_source(source: impl Into<String>, origin: impl Into<String>) -> Self {
        Self { source: Some(source.into()), origin: origin.into() }
    }

    /// The snapshot's template: `chat_template.jinja` (transformers 5.x), `chat_template.json`
    /// (4.x processors) or `chat_template` of `tokenizer_config.json`; built-in when none.
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let jinja = dir.join("chat_template.jinja");
        if jinja.exists() {
            let src = std::fs::read_to_string(&jinja).map_err(|e| Error::io(&jinja, e))?;
            return Ok(Self::from_source(src, jinja.display().to_string()));
        }
        for (name, key) in [("chat_template.json", "chat_template"), ("tokenizer_config.json", "chat_template")] {
            let p = dir.join(name);
            if !p.exists() {
                continue;
            }
            let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
            let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::Parse { file: p.display().to_string(), message: e.to_string() })?;
            if let Some(src) = v.get(key).and_then(|t| t.as_str()) {
                return Ok(Self::from_source(src, format!("{} ({key})", p.display())));
            }
        }
        Ok(Self::builtin())
    }

    /// The prompt of one user turn with `num_images` images before `text`, generation prompt
    /// appended.
    pub fn render_user_turn(&self, num_images: usize, text: &str) -> Result<String> {
        let Some(src) = &self.source else {
            return Ok(user_prompt(num_images, text));
        };
        let mut content: Vec<serde_json::Value> = (0..num_images).map(|_| serde_json::json!({"type": "image"})).collect();
        content.push(serde_json::json!({"type": "text", "text": text}));
        let messages = serde_json::json!([{"role": "user", "content": content}]);
        let err = |e: minijinja::Error| Error::Parse { file: self.origin.clone(), message: format!("chat template: {e:#}") };
        let mut env = minijinja::Environment::new();
        env.set_trim_blocks(true);
        env.set_lstrip_blocks(true);
        env.set_unknown_method_callback(minijinja_contrib::pycompat::unknown_method_callback);
        env.add_function("raise_exception", |msg: String| -> std::result::Result<String, minijinja::Error> {
            Err(minijinja::Error::new(minijinja::ErrorKind::InvalidOperation, msg))
        });
        let tmpl = env.template_from_str(src).map_err(err)?;
        tmpl.render(minijinja::context! {
            messages => minijinja::Value::from_serialize(&messages),
            add_generation_prompt => true,
        })
        .map_err(err)
    }
}

/// Replaces the `i`-th `<|image_pad|>` by `tokens[i]` copies (the processor's expansion).
pub fn expand_image_pads(prompt: &str, tokens: &[usize]) -> Result<String> {
    let parts: Vec<&str> = prompt.split(IMAGE_PAD).collect();
    if parts.len() != tokens.len() + 1 {
        return Err(Error::Input(format!("prompt has {} image placeholders for {} images", parts.len() - 1, tokens.len())));
    }
    let mut out = String::from(parts[0]);
    for (n, part) in tokens.iter().zip(&parts[1..]) {
        out.push_str(&IMAGE_PAD.repeat(*n));
        out.push_str(part);
    }
    Ok(out)
}

/// A `tokenizer.json` with the ids of Qwen's special tokens.
#[derive(Clone)]
pub struct QwenTokenizer {
    pub tokenizer: Tokenizer,
    pub pad_id: u32,
    pub im_end_id: Option<u32>,
}

impl std::fmt::Debug for QwenTokenizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "QwenTokenizer(vocab {})", self.tokenizer.get_vocab_size(true))
    }
}

impl QwenTokenizer {
    /// Reads `<dir>/tokenizer.json`.
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let path = dir.join("tokenizer.json");
        let tokenizer = Tokenizer::from_file(&path).map_err(|e| Error::Parse { file: path.display().to_string(), message: e.to_string() })?;
        let pad_id = tokenizer.token_to_id(PAD).unwrap_or(0);
        let im_end_id = tokenizer.token_to_id(IM_END);
        Ok(Self { tokenizer, pad_id, im_end_id })
    }

    /// The snapshot's vision placeholders must be the ids `config.json` names, or no image token
    /// of a prompt is recognised (an error naming both files, rather than a mismatch deep inside
    /// a forward pass).
    pub fn check_vision_ids(&self, config: &super::config::Qwen3VlConfig, dir: &Path) -> Result<()> {
        for (token, key, want) in [
            (IMAGE_PAD, "image_token_id", config.image_token_id),
            ("<|vision_start|>", "vision_start_token_id", config.vision_start_token_id),
            ("<|vision_end|>", "vision_end_token_id", config.vision_end_token_id),
        ] {
            if let Some(got) = self.tokenizer.token_to_id(token)
                && got != want
            {
                return Err(Error::config(
                    dir.join("tokenizer.json").display().to_string(),
                    token,
                    format!("has id {got}, but config.json's `{key}` is {want}"),
                ));
            }
        }
        Ok(())
    }

    /// Token ids of `text`, special tokens recognised, as HF's tokenizer call.
    pub fn encode(&self, text: &str) -> Result<Vec<u32>> {
        let enc = self.tokenizer.encode(text, true).map_err(|e| Error::Input(format!("tokenizer: {e}")))?;
        Ok(enc.get_ids().to_vec())
    }

    /// Id of one token (e.g. a named placeholder), or an error naming it.
    pub fn token_id(&self, token: &str) -> Result<u32> {
        self.tokenizer.token_to_id(token).ok_or_else(|| Error::Input(format!("token `{token}` is not in the vocabulary")))
    }

    /// The id a head's placeholder is found by: the token's own id when it is in the vocabulary,
    /// else the first id of its tokenisation (StarVLA's
    /// `tokenizer(token, add_special_tokens=False)["input_ids"][0]`, e.g. OFT's "🔍").
    pub fn placeholder_id(&self, token: &str) -> Result<u32> {
        if let Some(id) = self.tokenizer.token_to_id(token) {
            return Ok(id);
        }
        self.encode(token)?.first().copied().ok_or_else(|| Error::Input(format!("placeholder `{token}` tokenises to nothing")))
    }

    /// Vocabulary size including added tokens (the id the next added token gets).
    pub fn len(&self) -> usize {
        self.tokenizer.get_vocab_size(true)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Appends `tokens` as special tokens (never split, never merged); returns the id of the
    /// first. Tokens already present keep their ids and must then be consecutive.
    pub fn add_special_tokens(&mut self, tokens: &[String]) -> Result<u32> {
        if let Some(first) = tokens.first().and_then(|t| self.tokenizer.token_to_id(t)) {
            for (k, t) in tokens.iter().enumerate() {
                if self.tokenizer.token_to_id(t) != Some(first + k as u32) {
                    return Err(Error::Input(format!(
                        "tokenizer already holds `{}` but not `{t}` at id {}: cannot reuse its added tokens",
                        tokens[0],
                        first + k as u32
                    )));
                }
            }
            return Ok(first);
        }
        let first = self.len() as u32;
        let added: Vec<tokenizers::AddedToken> = tokens.iter().map(|t| tokenizers::AddedToken::from(t.clone(), true)).collect();
        self.tokenizer.add_special_tokens(added).map_err(|e| Error::Input(format!("adding {} tokens to the tokenizer: {e}", tokens.len())))?;
        for (k, t) in tokens.iter().enumerate() {
            if self.tokenizer.token_to_id(t) != Some(first + k as u32) {
                return Err(Error::Input(format!("added token `{t}` did not get id {}", first + k as u32)));
            }
        }
        Ok(first)
    }

    /// Text of `ids`, special tokens skipped.
    pub fn decode(&self, ids: &[u32]) -> Result<String> {
        self.tokenizer.decode(ids, true).map_err(|e| Error::Input(format!("tokenizer decode: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prompt_layout() {
        let p = user_prompt(2, "hi");
        assert_eq!(
            p,
            "<|im_start|>user\n<|vision_start|><|image_pad|><|vision_end|><|vision_start|><|image_pad|><|vision_end|>hi<|im_end|>\n<|im_start|>assistant\n"
        );
        let e = expand_image_pads(&p, &[1, 3]).unwrap();
        assert_eq!(e.matches(IMAGE_PAD).count(), 4);
        assert!(expand_image_pads(&p, &[1]).is_err());
    }
}
