//! UTF-8 bytes as ids `0..256`, then the padding id, then one id per special token. Special
//! tokens are matched greedily (longest first) before falling back to bytes.

use starvla_core::{Error, Result};

/// Byte-level tokenizer with special tokens.
#[derive(Debug, Clone)]
pub struct ByteTokenizer {
    specials: Vec<String>,
}

impl ByteTokenizer {
    pub const PAD: u32 = 256;

    pub fn new(specials: &[String]) -> Self {
        Self { specials: specials.to_vec() }
    }

    /// Total vocabulary: 256 bytes, padding and the specials.
    pub fn vocab_size(&self) -> usize {
        257 + self.specials.len()
    }

    /// The id of a special token.
    pub fn special_id(&self, token: &str) -> Result<u32> {
        self.specials
            .iter()
            .position(|s| s == token)
            .map(|i| 257 + i as u32)
            .ok_or_else(|| Error::Input(format!("`{token}` is not a special token of this backbone")))
    }

    pub fn encode(&self, text: &str) -> Vec<u32> {
        let mut by_len: Vec<(usize, &String)> = self.specials.iter().enumerate().collect();
        by_len.sort_by_key(|(_, s)| std::cmp::Reverse(s.len()));
        let bytes = text.as_bytes();
        let mut out = Vec::with_capacity(bytes.len());
        let mut i = 0;
        'outer: while i < bytes.len() {
            for (k, s) in &by_len {
                if !s.is_empty() && bytes[i..].starts_with(s.as_bytes()) {
                    out.push(257 + *k as u32);
                    i += s.len();
                    continue 'outer;
                }
            }
            out.push(bytes[i] as u32);
            i += 1;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specials_are_single_ids_and_bytes_pass_through() {
        let t = ByteTokenizer::new(&["<a>".into(), "<ab>".into()]);
        assert_eq!(t.encode("x<ab><a>é"), vec![b'x' as u32, 258, 257, 0xc3, 0xa9]);
        assert_eq!(t.vocab_size(), 259);
        assert!(t.special_id("<c>").is_err());
    }
}
