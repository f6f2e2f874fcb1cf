//! Constrained decoding of FAST answers: at every step only the BPE tokens that keep the answer
//! decodable to exactly `T * D` DCT coefficients, and the end token only once it does.
//!
//! StarVLA, openpi and LeRobot decode whatever the model generated and return zeros when it is not
//! a whole chunk (StarVLA's issues #35 and #428: untrained and early checkpoints produce such
//! answers all the time, and a zero chunk is a silent wrong action). Constraining the generation
//! instead makes every answer a chunk: the model's most likely *decodable* continuation. The FAST
//! BPE is byte-level and one coefficient is one character (up to 4 UTF-8 bytes), so a token may end
//! inside a character; the state of a partial answer is the characters completed plus the
//! continuation bytes still owed.

use std::collections::HashMap;

use starvla_core::{Error, Result};

/// Where a partial answer stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Utf8Progress {
    /// Whole characters (= DCT coefficients) so far.
    pub chars: usize,
    /// Continuation bytes the current character still needs (0: at a character boundary).
    pub owed: u8,
}

impl Utf8Progress {
    /// The progress after `bytes`, or `None` when they are not a UTF-8 continuation of it.
    pub fn after(self, bytes: &[u8]) -> Option<Self> {
        let mut s = self;
        for &b in bytes {
            if s.owed > 0 {
                if b & 0xC0 != 0x80 {
                    return None;
                }
                s.owed -= 1;
                if s.owed == 0 {
                    s.chars += 1;
                }
            } else {
                match b {
                    0x00..=0x7F => s.chars += 1,
                    0xC2..=0xDF => s.owed = 1,
                    0xE0..=0xEF => s.owed = 2,
                    0xF0..=0xF4 => s.owed = 3,
                    _ => return None,
                }
            }
        }
        Some(s)
    }
}

/// GPT-2's byte-level alphabet undone: the byte each vocabulary character stands for.
fn byte_level_decoding() -> HashMap<char, u8> {
    let printable = |b: u32| (0x21..=0x7E).contains(&b) || (0xA1..=0xAC).contains(&b) || (0xAE..=0xFF).contains(&b);
    let mut extra = 0;
    (0..=255u32)
        .map(|b| {
            let c = if printable(b) {
                b
            } else {
                extra += 1;
                255 + extra
            };
            (char::from_u32(c).expect("a BMP character"), b as u8)
        })
        .collect()
}

/// The BPE tokens allowed after each partial answer of a `T * D` chunk.
#[derive(Debug, Clone)]
pub struct ChunkLengthConstraint {
    /// Per BPE id, the bytes it decodes to.
    token_bytes: Vec<Vec<u8>>,
    /// `T * D`.
    chars: usize,
}

impl ChunkLengthConstraint {
    /// From the byte-level BPE's vocabulary (`id -> token string`, `n` ids) for chunks of
    /// `chars` coefficients.
    pub fn new(vocab: &HashMap<String, u32>, n: usize, chars: usize) -> Result<Self> {
        let table = byte_level_decoding();
        let mut token_bytes = vec![Vec::new(); n];
        for (token, &id) in vocab {
            let slot = token_bytes
                .get_mut(id as usize)
                .ok_or_else(|| Error::Input(format!("FAST tokenizer: token `{token}` has id {id}, outside its vocabulary of {n}")))?;
            // As tokenizers' ByteLevel decoder: a token whose characters are not all in the table
            // (FAST's initial alphabet, `chr(0..=max - min)`) stands for its own UTF-8 bytes.
            *slot = token.chars().map(|c| table.get(&c).copied()).collect::<Option<Vec<u8>>>().unwrap_or_else(|| token.as_bytes().to_vec());
        }
        if let Some(id) = token_bytes.iter().position(Vec::is_empty) {
            return Err(Error::Input(format!("FAST tokenizer: id {id} has no token")));
        }
        Ok(Self { token_bytes, chars })
    }

    /// Progress of the BPE ids emitted so far, or an error when they already break the chunk.
    pub fn progress(&self, emitted: &[u32]) -> Result<Utf8Progress> {
        emitted.iter().try_fold(Utf8Progress::default(), |p, &id| {
            let bytes = self.token_bytes.get(id as usize).ok_or_else(|| Error::Input(format!("FAST decode: token {id} is outside the BPE vocabulary")))?;
            p.after(bytes)
                .filter(|q| q.chars <= self.chars)
                .ok_or_else(|| Error::Input(format!("FAST decode: BPE token {id} does not continue the answer into a [{}]-coefficient chunk", self.chars)))
        })
    }

    /// After `emitted`: the BPE ids that may come next, and whether the answer may end here
    /// (exactly `T * D` whole characters). No ids and no end means the vocabulary cannot finish it.
    pub fn allowed(&self, emitted: &[u32]) -> Result<(Vec<u32>, bool)> {
        let p = self.progress(emitted)?;
        let complete = p.owed == 0 && p.chars == self.chars;
        let ids = if complete {
            Vec::new()
        } else {
            (0..self.token_bytes.len() as u32)
                .filter(|&id| p.after(&self.token_bytes[id as usize]).is_some_and(|q| q.chars < self.chars || (q.chars == self.chars && q.owed == 0)))
                .collect()
        };
        Ok((ids, complete))
    }

    /// The most tokens an answer can take (every token adds at least one byte).
    pub fn max_tokens(&self) -> usize {
        self.chars * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utf8_progress_counts_characters_across_token_boundaries() {
        let text = "a\u{0101}\u{0800}b"; // 1, 2, 3 and 1 bytes
        let bytes = text.as_bytes();
        let p = Utf8Progress::default().after(&bytes[..2]).unwrap();
        assert_eq!(p, Utf8Progress { chars: 1, owed: 1 });
        let p = p.after(&bytes[2..4]).unwrap();
        assert_eq!(p, Utf8Progress { chars: 2, owed: 2 });
        assert_eq!(p.after(&bytes[4..]).unwrap(), Utf8Progress { chars: 4, owed: 0 });
        assert!(Utf8Progress::default().after(&[0x80]).is_none(), "a continuation byte cannot start a character");
        assert!(Utf8Progress { chars: 0, owed: 1 }.after(b"a").is_none(), "an owed continuation byte must come");
    }

    #[test]
    fn byte_level_table_is_gpt2s() {
        let t = byte_level_decoding();
        assert_eq!(t.len(), 256);
        assert_eq!(t[&'!'], b'!');
        assert_eq!(t[&'\u{0100}'], 0); // GPT-2 maps byte 0 to U+0100, space to U+0120
        assert_eq!(t[&'\u{0120}'], b' ');
    }
}
