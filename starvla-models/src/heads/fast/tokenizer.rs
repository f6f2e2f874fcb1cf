//! The FAST action tokenizer (Pertsch et al. 2025, physical-intelligence/fast's
//! `UniversalActionProcessor`): a chunk `[T, D]` -> orthonormal DCT-II along time -> `x scale` ->
//! round half to even -> flatten row-major (coefficient k of every dimension, then k + 1) ->
//! `- min_token`, clipped at 0 -> one character per coefficient -> byte-level BPE ids.
//!
//! The BPE is fitted with the `tokenizers` crate exactly as `UniversalActionProcessor.fit` fits it
//! with the Python package (same engine): a `ByteLevelBPETokenizer`, `BpeTrainer(vocab_size,
//! min_frequency=2, initial_alphabet=chr(0..=max-min), max_token_length=10000)`. Directories in the
//! processor's `save_pretrained` layout load as they are (`processor_config.json` with `scale`,
//! `vocab_size`, `min_token`, `time_horizon`, `action_dim`, and `tokenizer.json`, at the top level
//! as on the hub or under `bpe_tokenizer/` as transformers 5 writes it), so a tokenizer fitted
//! elsewhere gives the same tokens here.
//!
//! Decoding is strict where the Python code returns zeros: ids outside the BPE vocabulary, bytes
//! that are not UTF-8 and a coefficient count other than `T * D` are errors naming the fault.
//! (`QwenFast` never generates such answers: [`super::length_constraint`].)

use std::collections::HashSet;
use std::path::Path;

use serde_json::{Value, json};
use starvla_core::{Error, Matrix, Result};
use tokenizers::decoders::byte_level::ByteLevel as ByteLevelDecoder;
use tokenizers::models::TrainerWrapper;
use tokenizers::models::bpe::{BPE, BpeTrainerBuilder};
use tokenizers::pre_tokenizers::byte_level::ByteLevel;
use tokenizers::{Tokenizer, processors::byte_level::ByteLevel as ByteLevelProcessor};

use super::dct::{dct_ortho, idct_ortho};
use super::length_constraint::ChunkLengthConstraint;

/// A fitted FAST tokenizer.
#[derive(Clone)]
pub struct FastTokenizer {
    pub bpe: Tokenizer,
    /// Multiplier of the DCT coefficients before rounding (FAST: 10).
    pub scale: f64,
    /// The BPE vocabulary size it was fitted for.
    pub vocab_size: usize,
    /// The smallest rounded coefficient of the fitting data (the character offset).
    pub min_token: i64,
    pub time_horizon: usize,
    pub action_dim: usize,
}

impl std::fmt::Debug for FastTokenizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "FastTokenizer(T {}, D {}, scale {}, min_token {}, bpe vocab {})",
            self.time_horizon,
            self.action_dim,
            self.scale,
            self.min_token,
            self.bpe.get_vocab_size(true)
        )
    }
}

/// Rounded, scaled DCT coefficients of a chunk, row-major `[T, D]` (`np.around`: half to even).
fn quantised_dct(chunk: &Matrix, scale: f64) -> Vec<i64> {
    let x: Vec<f64> = chunk.as_slice().iter().map(|&v| v as f64).collect();
    dct_ortho(&x, chunk.rows(), chunk.cols()).into_iter().map(|c| (c * scale).round_ties_even() as i64).collect()
}

fn to_chars(coeffs: &[i64], min_token: i64) -> Result<String> {
    coeffs
        .iter()
        .map(|&c| {
            let v = (c - min_token).max(0) as u32;
            char::from_u32(v).ok_or_else(|| Error::Input(format!("FAST encode: coefficient {c} maps to {v}, which is not a character")))
        })
        .collect()
}

/// A byte-level BPE as Python's `ByteLevelBPETokenizer()` builds it (untrained).
fn byte_level_bpe() -> Tokenizer {
    let mut tok = Tokenizer::new(BPE::default());
    tok.with_pre_tokenizer(Some(ByteLevel::new(false, true, true)));
    tok.with_post_processor(Some(ByteLevelProcessor::new(true, false, true)));
    tok.with_decoder(Some(ByteLevelDecoder::default()));
    tok
}

fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::Parse { file: path.display().to_string(), message: e.to_string() })
}

impl FastTokenizer {
    /// Fits the BPE on training chunks (all `[time_horizon, action_dim]`), as
    /// `UniversalActionProcessor.fit(chunks, scale, vocab_size)`.
    pub fn fit(chunks: &[Matrix], scale: f64, vocab_size: usize) -> Result<Self> {
        let first = chunks.first().ok_or_else(|| Error::Input("FAST fit: no action chunks".into()))?;
        let (t, d) = (first.rows(), first.cols());
        if let Some((i, c)) = chunks.iter().enumerate().find(|(_, c)| c.shape() != [t, d]) {
            return Err(Error::Input(format!("FAST fit: chunk {i} is {:?}, chunk 0 is [{t}, {d}]", c.shape())));
        }
        let coeffs: Vec<Vec<i64>> = chunks.iter().map(|c| quantised_dct(c, scale)).collect();
        let all = coeffs.iter().flatten();
        let (min_token, max_token) = all.fold((i64::MAX, i64::MIN), |(lo, hi), &c| (lo.min(c), hi.max(c)));
        if (max_token - min_token) as usize > vocab_size {
            return Err(Error::Input(format!("FAST fit: vocab size {vocab_size} is too small for the range of tokens {}", max_token - min_token)));
        }
        let strings = coeffs.iter().map(|c| to_chars(c, min_token)).collect::<Result<Vec<_>>>()?;
        let alphabet: HashSet<char> = (0..=(max_token - min_token) as u32).filter_map(char::from_u32).collect();
        let trainer = BpeTrainerBuilder::new()
            .vocab_size(vocab_size)
            .min_frequency(2)
            .show_progress(false)
            .special_tokens(vec![])
            .initial_alphabet(alphabet)
            .max_token_length(Some(10000))
            .build();
        let mut bpe = byte_level_bpe();
        bpe.train(&mut TrainerWrapper::BpeTrainer(trainer), strings.into_iter()).map_err(|e| Error::Input(format!("FAST fit: BPE training failed: {e}")))?;
        Ok(Self { bpe, scale, vocab_size, min_token, time_horizon: t, action_dim: d })
    }

    /// Loads a FAST processor directory. `time_horizon`/`action_dim` missing (or null) in
    /// `processor_config.json` take the model's; present ones must agree with it.
    pub fn from_dir(dir: &Path, time_horizon: usize, action_dim: usize) -> Result<Self> {
        let cfg_path = dir.join("processor_config.json");
        if !cfg_path.exists() {
            return Err(Error::Input(format!("FAST tokenizer directory `{}` has no processor_config.json", dir.display())));
        }
        let v = read_json(&cfg_path)?;
        let origin = cfg_path.display().to_string();
        let num = |key: &str| -> Result<Option<f64>> {
            match v.get(key) {
                None | Some(Value::Null) => Ok(None),
                Some(x) => x.as_f64().map(Some).ok_or_else(|| Error::config(&origin, key, "must be a number")),
            }
        };
        let need = |key: &str| -> Result<f64> { num(key)?.ok_or_else(|| Error::config(&origin, key, "is missing")) };
        let scale = need("scale")?;
        let vocab_size = need("vocab_size")? as usize;
        let min_token = need("min_token")?;
        if min_token.fract() != 0.0 {
            return Err(Error::config(&origin, "min_token", "must be an integer"));
        }
        let mut dims = [time_horizon, action_dim];
        for (slot, key) in dims.iter_mut().zip(["time_horizon", "action_dim"]) {
            if let Some(x) = num(key)?
                && x as usize != *slot
            {
                return Err(Error::config(&origin, key, format!("is {x}, the model's is {slot}")));
            }
        }
        let tok_path = [dir.join("tokenizer.json"), dir.join("bpe_tokenizer").join("tokenizer.json")]
            .into_iter()
            .find(|p| p.exists())
            .ok_or_else(|| Error::Input(format!("FAST tokenizer directory `{}` has no tokenizer.json", dir.display())))?;
        let bpe = Tokenizer::from_file(&tok_path).map_err(|e| Error::Parse { file: tok_path.display().to_string(), message: e.to_string() })?;
        Ok(Self { bpe, scale, vocab_size, min_token: min_token as i64, time_horizon: dims[0], action_dim: dims[1] })
    }

    /// Writes the hub layout: `processor_config.json` + `tokenizer.json`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let cfg = json!({
            "action_dim": self.action_dim,
            "min_token": self.min_token,
            "processor_class": "UniversalActionProcessor",
            "scale": self.scale,
            "time_horizon": self.time_horizon,
            "vocab_size": self.vocab_size,
        });
        let p = dir.join("processor_config.json");
        std::fs::write(&p, serde_json::to_string_pretty(&cfg).expect("json")).map_err(|e| Error::io(&p, e))?;
        let t = dir.join("tokenizer.json");
        self.bpe.save(&t, true).map_err(|e| Error::Input(format!("{}: {e}", t.display())))
    }

    /// Size of the BPE vocabulary (ids `0..n`).
    pub fn bpe_vocab_size(&self) -> usize {
        self.bpe.get_vocab_size(true)
    }

    /// The constraint that keeps a generated answer decodable to one `[time_horizon, action_dim]` chunk.
    pub fn length_constraint(&self) -> Result<ChunkLengthConstraint> {
        ChunkLengthConstraint::new(&self.bpe.get_vocab(true), self.bpe_vocab_size(), self.time_horizon * self.action_dim)
    }

    /// BPE ids of one chunk `[time_horizon, action_dim]`.
    pub fn encode(&self, chunk: &Matrix) -> Result<Vec<u32>> {
        if chunk.shape() != [self.time_horizon, self.action_dim] {
            return Err(Error::Input(format!("FAST encode: chunk is {:?}, the tokenizer takes [{}, {}]", chunk.shape(), self.time_horizon, self.action_dim)));
        }
        let s = to_chars(&quantised_dct(chunk, self.scale), self.min_token)?;
        let enc = self.bpe.encode(s, true).map_err(|e| Error::Input(format!("FAST encode: {e}")))?;
        Ok(enc.get_ids().to_vec())
    }

    /// The chunk `[time_horizon, action_dim]` that BPE ids decode to, or an error saying why the
    /// sequence is malformed.
    pub fn decode(&self, ids: &[u32]) -> Result<Matrix> {
        let n = self.bpe_vocab_size();
        if let Some(bad) = ids.iter().find(|&&i| i as usize >= n) {
            return Err(Error::Input(format!("FAST decode: token {bad} is outside the BPE vocabulary of {n}")));
        }
        let text = self.bpe.decode(ids, false).map_err(|e| Error::Input(format!("FAST decode: {e}")))?;
        if text.contains(char::REPLACEMENT_CHARACTER) {
            return Err(Error::Input("FAST decode: the tokens' bytes are not valid UTF-8 (a coefficient was cut in half)".into()));
        }
        let coeffs: Vec<f64> = text.chars().map(|c| (c as i64 + self.min_token) as f64 / self.scale).collect();
        let (t, d) = (self.time_horizon, self.action_dim);
        if coeffs.len() != t * d {
            return Err(Error::Input(format!(
                "FAST decode: {} tokens decode to {} DCT coefficients, a [{t}, {d}] chunk needs {}",
                ids.len(),
                coeffs.len(),
                t * d
            )));
        }
        let x = idct_ortho(&coeffs, t, d);
        Matrix::new(t, d, x.into_iter().map(|v| v as f32).collect())
    }

    /// The largest error per value that quantisation allows after decoding: rounding moves each
    /// coefficient by at most `0.5 / scale`, and the orthonormal inverse turns that into at most
    /// `0.5 / scale * sqrt(T)` per value (Cauchy-Schwarz over the `T` coefficients of a column).
    pub fn quantisation_bound(&self) -> f64 {
        0.5 / self.scale * (self.time_horizon as f64).sqrt()
    }
}
