//! Multimodal RoPE positions of mixed image + text sequences (HF `Qwen3VLModel.get_rope_index`).
//!
//! Text tokens advance all three axes (t, h, w) together. An image of `(t, h, w)` patches becomes
//! `t * h/m * w/m` tokens whose temporal index stays at the start position, height and width
//! indices run over the merged grid from it; the next token starts at
//! `start + max(h, w) / m`. Padding (left or right) is skipped and gets position 0.

use starvla_core::{Error, Result};

/// Positions `[3][B][L]` and, per sequence, `max position + 1 - real length` (HF's
/// `rope_deltas`, what decoding adds to the text position of each new token).
#[derive(Debug, Clone, PartialEq)]
pub struct RopeIndex {
    pub positions: [Vec<Vec<i64>>; 3],
    pub deltas: Vec<i64>,
}

impl RopeIndex {
    /// Next position of each sequence (all three axes), after the prompt.
    pub fn next_positions(&self, mask: &[Vec<bool>]) -> Vec<i64> {
        mask.iter().zip(&self.deltas).map(|(m, d)| m.iter().filter(|&&x| x).count() as i64 + d).collect()
    }

    /// Flat `[3 * B * L]` in axis-major order.
    pub fn flat(&self) -> Vec<i64> {
        self.positions.iter().flat_map(|a| a.iter().flatten().copied()).collect()
    }
}

/// `input_ids`: `[B][L]`; `mask`: `[B][L]` (`true` = real); `grids`: `(t, h, w)` of every image in
/// batch order. An image is a maximal run of `image_token_id` tokens.
pub fn rope_index(input_ids: &[Vec<u32>], mask: &[Vec<bool>], image_token_id: u32, grids: &[[usize; 3]], spatial_merge_size: usize) -> Result<RopeIndex> {
    let b = input_ids.len();
    let l = input_ids.first().map_or(0, |r| r.len());
    let mut positions: [Vec<Vec<i64>>; 3] = std::array::from_fn(|_| vec![vec![0i64; l]; b]);
    let mut deltas = Vec::with_capacity(b);
    let mut grid_iter = grids.iter();
    let m = spatial_merge_size;
    for bi in 0..b {
        let real: Vec<usize> = (0..l).filter(|&j| mask[bi][j]).collect();
        let mut out: Vec<[i64; 3]> = Vec::with_capacity(real.len());
        let mut current: i64 = 0;
        let mut k = 0;
        while k < real.len() {
            let is_image = input_ids[bi][real[k]] == image_token_id;
            let mut end = k;
            while end < real.len() && (input_ids[bi][real[end]] == image_token_id) == is_image {
                end += 1;
            }
            if is_image {
                let &[t, h, w] = grid_iter.next().ok_or_else(|| Error::Input("more image token runs than images".into()))?;
                let (gh, gw) = (h / m, w / m);
                let n = t * gh * gw;
                if n != end - k {
                    return Err(Error::Input(format!("image of grid {:?} needs {n} tokens, the prompt has {}", [t, h, w], end - k)));
                }
                for i in 0..n {
                    let wpos = (i % gw) as i64;
                    let hpos = (i / (gw * t)) as i64;
                    out.push([current, current + hpos, current + wpos]);
                }
                current += (h.max(w) / m) as i64;
            } else {
                for i in 0..(end - k) {
                    let p = current + i as i64;
                    out.push([p, p, p]);
                }
                current += (end - k) as i64;
            }
            k = end;
        }
        let max = out.iter().flat_map(|p| p.iter().copied()).max().unwrap_or(-1);
        deltas.push(max + 1 - real.len() as i64);
        for (j, p) in real.iter().zip(&out) {
            for a in 0..3 {
                positions[a][bi][*j] = p[a];
            }
        }
    }
    if grid_iter.next().is_some() {
        return Err(Error::Input("more images than image token runs in the prompts".into()));
    }
    Ok(RopeIndex { positions, deltas })
}
