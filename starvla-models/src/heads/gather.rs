//! Reading hidden states at named token positions.

use burn::tensor::{Int, Tensor, TensorData, backend::Backend};
use starvla_core::{Error, Result};

/// `hidden`: `[B, L, H]`, `positions[b]`: `n` indices per example -> `[B, n, H]`.
pub fn gather_positions<B: Backend>(hidden: &Tensor<B, 3>, positions: &[Vec<usize>], n: usize) -> Result<Tensor<B, 3>> {
    let [b, l, h] = hidden.dims();
    if positions.len() != b {
        return Err(Error::Input(format!("{} position lists for a batch of {b}", positions.len())));
    }
    let mut flat = Vec::with_capacity(b * n);
    for (i, p) in positions.iter().enumerate() {
        if p.len() != n {
            return Err(Error::Input(format!("example {i}: found {} placeholder tokens in the prompt, expected {n}", p.len())));
        }
        flat.extend(p.iter().map(|&j| (i * l + j) as i64));
    }
    let idx = Tensor::<B, 1, Int>::from_data(TensorData::new(flat, [b * n]), &hidden.device());
    Ok(hidden.clone().reshape([b * l, h]).select(0, idx).reshape([b, n, h]))
}
