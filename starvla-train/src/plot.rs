//! `training_curves.png`: the loss (log scale; eval action MSE as dots) and the learning rate
//! against the step, drawn from `metrics.jsonl` at every save. Drawn here (a few lines, a 3x5
//! pixel font for the numbers) so the binary needs no font files or plotting stack.

use std::collections::BTreeMap;
use std::path::Path;

use starvla_core::atomic::write_atomic;
use starvla_core::{Error, Result};

use crate::trainer::LogLine;

const W: usize = 720;
const PANEL_H: usize = 240;
const MARGIN_L: usize = 80;
const MARGIN_R: usize = 16;
const MARGIN_T: usize = 18;
const MARGIN_B: usize = 22;

struct Canvas {
    w: usize,
    h: usize,
    px: Vec<[u8; 3]>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Self {
        Self { w, h, px: vec![[255; 3]; w * h] }
    }

    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.px[y as usize * self.w + x as usize] = c;
        }
    }

    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            self.set(x.round() as i64, y.round() as i64, c);
            self.set(x.round() as i64, y.round() as i64 + 1, c);
        }
    }

    fn dot(&mut self, x: f64, y: f64, c: [u8; 3]) {
        for dx in -2..=2 {
            for dy in -2..=2 {
                self.set(x.round() as i64 + dx, y.round() as i64 + dy, c);
            }
        }
    }

    /// Text in a 3x5 font scaled by 2 (digits, `.`, `-`, `e`, `+` and the letters used below).
    fn text(&mut self, x: usize, y: usize, s: &str, c: [u8; 3]) {
        let mut cx = x;
        for ch in s.chars() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits & (0b100 >> col) != 0 {
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            self.set((cx + col * 2 + dx) as i64, (y + row * 2 + dy) as i64, c);
                        }
                    }
                }
            }
            cx += 8;
        }
    }

    fn png(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.w as u32, self.h as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().map_err(|e| Error::Input(format!("png: {e}")))?;
            let flat: Vec<u8> = self.px.iter().flatten().copied().collect();
            wr.write_image_data(&flat).map_err(|e| Error::Input(format!("png: {e}")))?;
        }
        Ok(out)
    }
}

fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 3, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        'e' => [0, 7, 7, 4, 7],
        'a' => [0, 7, 1, 7, 7],
        'b' => [4, 4, 7, 5, 7],
        'd' => [1, 1, 7, 5, 7],
        ':' => [0, 2, 0, 2, 0],
        'g' => [7, 5, 7, 1, 7],
        'i' => [2, 0, 2, 2, 2],
        'l' => [6, 2, 2, 2, 7],
        'm' => [0, 7, 7, 5, 5],
        'n' => [0, 6, 5, 5, 5],
        'o' => [0, 7, 5, 5, 7],
        'p' => [0, 7, 5, 7, 4],
        'r' => [0, 7, 4, 4, 4],
        's' => [0, 7, 6, 1, 7],
        't' => [4, 7, 4, 4, 3],
        'v' => [0, 5, 5, 5, 2],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        _ => [0; 5],
    }
}

fn fmt_num(v: f64, fine: bool) -> String {
    if fine {
        format!("{v:.3e}")
    } else if v == 0.0 {
        "0".into()
    } else if (1e-2..1e4).contains(&v.abs()) {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.1e}")
    }
}

/// One panel: `series` (x, y) as lines, `dots` as points, y on a log scale when `log`.
/// Left edge of an x-axis label centred on `x`, kept inside the image (the last tick sits at the
/// right margin, narrower than a long step number).
fn x_label_start(x: f64, label: &str) -> usize {
    let width = label.chars().count() * 8;
    (x as usize).saturating_sub(width / 2).min(W.saturating_sub(width))
}

fn panel(c: &mut Canvas, top: usize, title: &str, series: &[(f64, f64)], dots: &[(f64, f64)], log: bool, x_max: f64) {
    let (x0, x1) = (MARGIN_L as f64, (W - MARGIN_R) as f64);
    let (y0, y1) = ((top + PANEL_H - MARGIN_B) as f64, (top + MARGIN_T) as f64);
    let tf = |v: f64| if log { v.max(1e-12).log10() } else { v };
    let vals: Vec<f64> = series.iter().chain(dots).map(|p| tf(p.1)).filter(|v| v.is_finite()).collect();
    let (mut lo, mut hi) = vals.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        (lo, hi) = (lo - 0.5, hi + 0.5);
    }
    let grey = [200, 200, 200];
    let black = [0, 0, 0];
    c.line((x0, y0), (x1, y0), black);
    c.line((x0, y0), (x0, y1), black);
    for k in 0..=4 {
        let v = lo + (hi - lo) * k as f64 / 4.0;
        let y = y0 + (y1 - y0) * k as f64 / 4.0;
        c.line((x0, y), (x1, y), if k == 0 { black } else { grey });
        // A narrow range (a flat learning rate) needs more digits to tell the ticks apart.
        let fine = !log && (hi - lo) < 1e-2 * hi.abs().max(lo.abs());
        let label = fmt_num(if log { 10f64.powf(v) } else { v }, fine);
        c.text(4, (y as usize).saturating_sub(5), &label, black);
    }
    for k in 0..=4 {
        let step = x_max * k as f64 / 4.0;
        let x = x0 + (x1 - x0) * k as f64 / 4.0;
        let label = fmt_num(step.round(), false);
        c.text(x_label_start(x, &label), y0 as usize + 6, &label, black);
    }
    c.text(MARGIN_L + 8, top + 2, title, black);
    let map = |(sx, sy): (f64, f64)| (x0 + (x1 - x0) * sx / x_max.max(1.0), y0 + (y1 - y0) * (tf(sy) - lo) / (hi - lo));
    for w in series.windows(2) {
        if tf(w[0].1).is_finite() && tf(w[1].1).is_finite() {
            c.line(map(w[0]), map(w[1]), [31, 119, 180]);
        }
    }
    for &d in dots {
        let (x, y) = map(d);
        c.dot(x, y, [214, 39, 40]);
    }
}

/// Reads `metrics.jsonl` (later lines win for a repeated step, as after a resume).
pub fn read_metrics(path: &Path) -> Result<Vec<LogLine>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut by_step = BTreeMap::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let l: LogLine = serde_json::from_str(line).map_err(|e| Error::Parse {
            file: format!("{}:{}", path.display(), i + 1),
            message: e.to_string(),
        })?;
        by_step.insert(l.step, l);
    }
    Ok(by_step.into_values().collect())
}

/// The PNG of the curves in `lines`.
pub fn render_curves(lines: &[LogLine]) -> Result<Vec<u8>> {
    let mut c = Canvas::new(W, 2 * PANEL_H);
    let x_max = lines.last().map_or(1.0, |l| l.step as f64);
    let loss: Vec<(f64, f64)> = lines.iter().map(|l| (l.step as f64, l.loss)).collect();
    let eval: Vec<(f64, f64)> = lines.iter().filter_map(|l| l.eval_action_mse.map(|m| (l.step as f64, m))).collect();
    let lr: Vec<(f64, f64)> = lines
        .iter()
        .map(|l| (l.step as f64, l.lr.get("base").copied().or_else(|| l.lr.values().next().copied()).unwrap_or(0.0)))
        .collect();
    panel(&mut c, 0, "loss (log)  eval mse: dots", &loss, &eval, true, x_max);
    panel(&mut c, PANEL_H, "learning rate (base)", &lr, &[], false, x_max);
    c.png()
}

/// Redraws `out` from the run's `metrics.jsonl`.
pub fn write_curves(metrics: &Path, out: &Path) -> Result<()> {
    let lines = read_metrics(metrics)?;
    write_atomic(out, &render_curves(&lines)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn x_labels_stay_inside_the_image() {
        let right = (W - MARGIN_R) as f64;
        for label in ["0", "1500", "15000", "1500000"] {
            let start = x_label_start(right, label);
            assert!(start + label.len() * 8 <= W, "{label} ends at {}", start + label.len() * 8);
        }
        // Away from the edge a label is centred on its tick.
        assert_eq!(x_label_start(400.0, "1500"), 384);
        assert_eq!(x_label_start(MARGIN_L as f64, "0"), MARGIN_L - 4);
    }
}
