//! **FAST** (Pertsch et al. 2025, "FAST: Efficient Action Tokenization for Vision-Language-Action
//! Models"; StarVLA's `QwenFast`, after pi0-FAST): actions become discrete tokens the VLM predicts
//! as its answer.
//!
//! - [`dct`]: the orthonormal DCT-II along time and its inverse;
//! - [`tokenizer`]: scale, round, offset, byte-level BPE (fitted here or loaded from a FAST
//!   processor directory);
//! - [`length_constraint`]: which BPE tokens keep a partial answer decodable to one chunk;
//! - [`head`]: the FAST head over any backbone with a language-model head (`QwenFast` on the
//!   Qwen-VL backbone): BPE id `k` is the LLM token `<robot_action_k>`, training is causal-LM
//!   cross-entropy on the action answer, inference a generation constrained to answers that
//!   decode to one chunk.

pub mod dct;
pub mod head;
pub mod length_constraint;
pub mod tokenizer;

pub use head::{FastHead, action_token_names};
pub use tokenizer::FastTokenizer;

/// LLM tokens appended for FAST (StarVLA: 2048, Qwen3-VL ids 151669..153716).
pub const ACTION_TOKEN_COUNT: usize = 2048;

/// The LLM token of BPE id `k`.
pub fn action_token(k: usize) -> String {
    format!("<robot_action_{k}>")
}
