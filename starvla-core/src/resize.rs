//! Image resizing exactly as Pillow's `Image.resize` does it (what StarVLA's loader calls, with
//! Pillow's default bicubic filter): separable convolution whose support widens with the
//! downscale factor (antialiasing), 22-bit fixed-point coefficients, horizontal pass first with
//! 8-bit rounding in between. Port of Pillow's `libImaging/Resample.c`.

use crate::RgbImage;

/// Pillow's resampling filters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Filter {
    /// Pillow's default for `Image.resize` (a = -0.5).
    Bicubic,
    Bilinear,
}

impl Filter {
    fn support(self) -> f64 {
        match self {
            Filter::Bicubic => 2.0,
            Filter::Bilinear => 1.0,
        }
    }

    fn eval(self, x: f64) -> f64 {
        let x = x.abs();
        match self {
            Filter::Bilinear => (1.0 - x).max(0.0),
            Filter::Bicubic => {
                const A: f64 = -0.5;
                if x < 1.0 {
                    ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
                } else if x < 2.0 {
                    (((x - 5.0) * x + 8.0) * x - 4.0) * A
                } else {
                    0.0
                }
            }
        }
    }
}

const PRECISION_BITS: u32 = 32 - 8 - 2;

/// Per output pixel: first input index and fixed-point weights.
fn coefficients(in_size: usize, out_size: usize, filter: Filter) -> Vec<(usize, Vec<i32>)> {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = filter.support() * filterscale;
    let ss = 1.0 / filterscale;
    (0..out_size)
        .map(|xx| {
            let center = (xx as f64 + 0.5) * scale;
            let xmin = ((center - support + 0.5) as i64).max(0) as usize;
            let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
            let mut k: Vec<f64> = (xmin..xmax).map(|x| filter.eval((x as f64 - center + 0.5) * ss)).collect();
            let ww: f64 = k.iter().sum();
            if ww != 0.0 {
                k.iter_mut().for_each(|w| *w /= ww);
            }
            let one = (1u32 << PRECISION_BITS) as f64;
            let kk = k.iter().map(|&w| if w < 0.0 { (-0.5 + w * one) as i32 } else { (0.5 + w * one) as i32 }).collect();
            (xmin, kk)
        })
        .collect()
}

fn clip8(v: i32) -> u8 {
    (v >> PRECISION_BITS).clamp(0, 255) as u8
}

/// Resizes to `width x height` like Pillow's `Image.resize((width, height), filter)`.
///
/// The same integer sums as Pillow's, arranged for the CPU: the horizontal pass sums a pixel's
/// three channels together over its taps, the vertical pass adds whole input rows into one row of
/// accumulators (contiguous, so it vectorises). Integer addition does not depend on the order, so
/// the result is Pillow's bit for bit.
pub fn resize(img: &RgbImage, width: usize, height: usize, filter: Filter) -> RgbImage {
    let (w0, h0) = (img.width(), img.height());
    let horizontal = (width != w0).then(|| {
        let cx = coefficients(w0, width, filter);
        let src = img.as_bytes();
        let mut out = vec![0u8; width * h0 * 3];
        for (row_in, row_out) in src.chunks_exact(w0 * 3).zip(out.chunks_exact_mut(width * 3)) {
            for ((xmin, kk), px) in cx.iter().zip(row_out.chunks_exact_mut(3)) {
                let taps = &row_in[xmin * 3..(xmin + kk.len()) * 3];
                let mut acc = [1i32 << (PRECISION_BITS - 1); 3];
                for (p, &k) in taps.chunks_exact(3).zip(kk) {
                    acc[0] += p[0] as i32 * k;
                    acc[1] += p[1] as i32 * k;
                    acc[2] += p[2] as i32 * k;
                }
                px[0] = clip8(acc[0]);
                px[1] = clip8(acc[1]);
                px[2] = clip8(acc[2]);
            }
        }
        out
    });
    if height == h0 {
        let data = horizontal.unwrap_or_else(|| img.as_bytes().to_vec());
        return RgbImage::new(width, height, data).expect("sizes match by construction");
    }
    let (data, w): (&[u8], usize) = match &horizontal {
        Some(d) => (d, width),
        None => (img.as_bytes(), w0),
    };
    let cy = coefficients(h0, height, filter);
    let row = w * 3;
    let mut out = vec![0u8; row * height];
    let mut acc = vec![0i32; row];
    for ((ymin, kk), row_out) in cy.iter().zip(out.chunks_exact_mut(row)) {
        acc.fill(1 << (PRECISION_BITS - 1));
        for (i, &k) in kk.iter().enumerate() {
            let src = &data[(ymin + i) * row..(ymin + i + 1) * row];
            for (a, &v) in acc.iter_mut().zip(src) {
                *a += v as i32 * k;
            }
        }
        for (o, &a) in row_out.iter_mut().zip(&acc) {
            *o = clip8(a);
        }
    }
    RgbImage::new(width, height, out).expect("sizes match by construction")
}
