//! The orthonormal DCT-II along time and its inverse (DCT-III), as `scipy.fft.dct(x, axis=0,
//! norm="ortho")` and `idct(..., norm="ortho")`: FAST compresses an action chunk `[T, D]` into
//! `T` frequency coefficients per dimension.

/// Orthonormal DCT-II of each column of the row-major `[t, d]` matrix `x`:
/// `X[k] = s_k * sum_n x[n] cos(pi (n + 1/2) k / t)`, `s_0 = sqrt(1/t)`, `s_k = sqrt(2/t)`.
pub fn dct_ortho(x: &[f64], t: usize, d: usize) -> Vec<f64> {
    assert_eq!(x.len(), t * d, "dct_ortho: {} values for [{t}, {d}]", x.len());
    let basis = basis(t);
    let mut out = vec![0.0; t * d];
    for k in 0..t {
        for n in 0..t {
            let c = basis[k * t + n];
            for j in 0..d {
                out[k * d + j] += c * x[n * d + j];
            }
        }
    }
    out
}

/// The inverse of [`dct_ortho`] (orthonormal DCT-III): `x[n] = sum_k s_k X[k] cos(pi (n + 1/2) k / t)`.
pub fn idct_ortho(coeffs: &[f64], t: usize, d: usize) -> Vec<f64> {
    assert_eq!(coeffs.len(), t * d, "idct_ortho: {} values for [{t}, {d}]", coeffs.len());
    let basis = basis(t);
    let mut out = vec![0.0; t * d];
    for n in 0..t {
        for k in 0..t {
            let c = basis[k * t + n];
            for j in 0..d {
                out[n * d + j] += c * coeffs[k * d + j];
            }
        }
    }
    out
}

/// `[k, n]` entries `s_k cos(pi (n + 1/2) k / t)` of the orthonormal DCT-II matrix.
fn basis(t: usize) -> Vec<f64> {
    let mut m = vec![0.0; t * t];
    for k in 0..t {
        let s = if k == 0 { (1.0 / t as f64).sqrt() } else { (2.0 / t as f64).sqrt() };
        for n in 0..t {
            m[k * t + n] = s * (std::f64::consts::PI * (n as f64 + 0.5) * k as f64 / t as f64).cos();
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_undoes_forward() {
        let x: Vec<f64> = (0..24).map(|i| ((i * 7) % 11) as f64 - 5.0).collect();
        let back = idct_ortho(&dct_ortho(&x, 8, 3), 8, 3);
        for (a, b) in x.iter().zip(&back) {
            assert!((a - b).abs() < 1e-12);
        }
    }
}
