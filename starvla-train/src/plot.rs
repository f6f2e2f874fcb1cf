//! `training_curves.png`, redrawn from `metrics.jsonl` at every save with `plotters`: three
//! panels over the optimizer step, each with labelled axes and a legend:
//!
//! 1. the training objective and the held-out action MSE (normalised units, log scale);
//! 2. the closed-loop success rate in the simulator (`trainer.sim_eval`) with its 95% Wilson
//!    interval, in percent;
//! 3. the learning rate of the base group.
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (`assets/`, Bitstream Vera licence), so
//! nothing depends on the fonts a machine has.

use std::path::Path;

use plotters::prelude::*;
use starvla_core::atomic::write_atomic;
use starvla_core::{Error, Result};

use crate::metrics::LogLine;
pub use crate::metrics::read_metrics;

const W: u32 = 900;
const PANEL_H: u32 = 300;
const FONT: &str = "sans-serif";

fn perr(e: impl std::fmt::Display) -> Error {
    Error::Input(format!("drawing the training curves: {e}"))
}

/// Registers the embedded font under [`FONT`] once per process.
fn font() -> Result<()> {
    static FONT_OK: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *FONT_OK.get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, include_bytes!("../assets/DejaVuSans.ttf")).is_ok());
    if ok { Ok(()) } else { Err(perr("the embedded DejaVu Sans font did not load")) }
}

/// `[lo, hi]` of positive finite values, padded by a factor of 1.5 each way for a log axis.
fn log_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values.filter(|v| v.is_finite() && *v > 0.0).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() { 1e-3..1.0 } else { lo / 1.5..hi * 1.5 }
}

fn legend<'a, 'b: 'a, C: CoordTranslate>(chart: &mut ChartContext<'a, BitMapBackend<'b>, C>) -> Result<()> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()
        .map_err(perr)
}

/// A panel's chart: its title above, room for the axis labels.
fn panel<'a, 'b>(area: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>, title: &str) -> ChartBuilder<'a, 'b, BitMapBackend<'b>> {
    let mut b = ChartBuilder::on(area);
    b.caption(title, (FONT, 20)).margin(12).x_label_area_size(40).y_label_area_size(80);
    b
}

/// Panel 1: the objective as a line, the held-out action MSE as dots joined by a line.
fn loss_panel(area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>, lines: &[LogLine], x_max: f64) -> Result<()> {
    let loss: Vec<(f64, f64)> = lines.iter().filter(|l| l.loss > 0.0 && l.loss.is_finite()).map(|l| (l.step as f64, l.loss)).collect();
    let eval: Vec<(f64, f64)> = lines.iter().filter_map(|l| l.eval_action_mse.filter(|m| *m > 0.0 && m.is_finite()).map(|m| (l.step as f64, m))).collect();
    let y = log_range(loss.iter().chain(&eval).map(|p| p.1));
    let mut chart = panel(area, "Training objective and held-out action error").build_cartesian_2d(0f64..x_max, y.log_scale()).map_err(perr)?;
    chart
        .configure_mesh()
        .x_desc("optimizer step")
        .y_desc("normalised action units (log)")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .draw()
        .map_err(perr)?;
    let blue = RGBColor(31, 119, 180);
    let red = RGBColor(214, 39, 40);
    chart
        .draw_series(LineSeries::new(loss, blue.stroke_width(2)))
        .map_err(perr)?
        .label("training objective (loss_scale-weighted)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
    if !eval.is_empty() {
        chart.draw_series(LineSeries::new(eval.clone(), red.stroke_width(1))).map_err(perr)?;
        chart
            .draw_series(eval.iter().map(|&p| Circle::new(p, 4, red.filled())))
            .map_err(perr)?
            .label("held-out action MSE")
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, red.filled()));
    }
    legend(&mut chart)
}

/// Panel 2: closed-loop success (%) with its 95% interval at each evaluation step.
fn closed_loop_panel(area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>, lines: &[LogLine], x_max: f64) -> Result<()> {
    let evals: Vec<(f64, &crate::metrics::ClosedLoop)> = lines.iter().filter_map(|l| l.closed_loop.as_ref().map(|c| (l.step as f64, c))).collect();
    let title = match evals.first() {
        Some((_, c)) => format!("Closed-loop success on {} ({} episodes per evaluation)", c.task, c.episodes),
        None => "Closed-loop success (no trainer.sim_eval in this run)".to_string(),
    };
    let mut chart = panel(area, &title).build_cartesian_2d(0f64..x_max, 0f64..100f64).map_err(perr)?;
    chart.configure_mesh().x_desc("optimizer step").y_desc("success rate (%)").label_style((FONT, 14)).axis_desc_style((FONT, 15)).draw().map_err(perr)?;
    if evals.is_empty() {
        return Ok(());
    }
    let green = RGBColor(44, 160, 44);
    chart
        .draw_series(
            evals.iter().map(|(x, c)| ErrorBar::new_vertical(*x, 100.0 * c.ci95[0], 100.0 * c.success_rate, 100.0 * c.ci95[1], green.stroke_width(2), 10)),
        )
        .map_err(perr)?
        .label("success rate, 95% Wilson interval")
        .legend(move |(x, y)| PathElement::new(vec![(x, y - 6), (x, y + 6)], green.stroke_width(2)));
    chart.draw_series(LineSeries::new(evals.iter().map(|(x, c)| (*x, 100.0 * c.success_rate)), green.stroke_width(1))).map_err(perr)?;
    legend(&mut chart)
}

/// Panel 3: the learning rate of the `base` group (else the first group).
fn lr_panel(area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>, lines: &[LogLine], x_max: f64) -> Result<()> {
    let lr: Vec<(f64, f64)> =
        lines.iter().map(|l| (l.step as f64, l.lr.get("base").copied().or_else(|| l.lr.values().next().copied()).unwrap_or(0.0))).collect();
    let hi = lr.iter().map(|p| p.1).fold(0.0f64, f64::max);
    let hi = if hi > 0.0 { hi * 1.1 } else { 1.0 };
    let mut chart = panel(area, "Learning rate (base group)").build_cartesian_2d(0f64..x_max, 0f64..hi).map_err(perr)?;
    chart
        .configure_mesh()
        .x_desc("optimizer step")
        .y_desc("learning rate")
        .y_label_formatter(&|v| format!("{v:.1e}"))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .draw()
        .map_err(perr)?;
    let purple = RGBColor(148, 103, 189);
    chart
        .draw_series(LineSeries::new(lr, purple.stroke_width(2)))
        .map_err(perr)?
        .label("scheduled learning rate")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], purple.stroke_width(2)));
    legend(&mut chart)
}

/// The PNG of the curves in `lines` (`W` x 3 panels).
pub fn render_curves(lines: &[LogLine]) -> Result<Vec<u8>> {
    font()?;
    let (w, h) = (W, 3 * PANEL_H);
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(perr)?;
        let x_max = lines.last().map_or(1.0, |l| l.step.max(1) as f64);
        let panels = root.split_evenly((3, 1));
        loss_panel(&panels[0], lines, x_max)?;
        closed_loop_panel(&panels[1], lines, x_max)?;
        lr_panel(&panels[2], lines, x_max)?;
        root.present().map_err(perr)?;
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(perr)?;
        wr.write_image_data(&rgb).map_err(perr)?;
    }
    Ok(out)
}

/// Redraws `out` from the run's `metrics.jsonl`.
pub fn write_curves(metrics: &Path, out: &Path) -> Result<()> {
    let lines = read_metrics(metrics)?;
    write_atomic(out, &render_curves(&lines)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::ClosedLoop;

    fn line(step: u64, loss: f64, eval: Option<f64>, success: Option<f64>) -> LogLine {
        LogLine {
            step,
            loss,
            losses: Default::default(),
            lr: [("base".to_string(), 1e-3 / step as f64)].into_iter().collect(),
            grad_norm: 1.0,
            samples_per_s: 10.0,
            eval_action_mse: eval,
            closed_loop: success.map(|r| ClosedLoop {
                task: "reach-v3".into(),
                episodes: 20,
                successes: (20.0 * r) as usize,
                success_rate: r,
                ci95: [(r - 0.2).max(0.0), (r + 0.1).min(1.0)],
                results: "results.json".into(),
                videos: Vec::new(),
            }),
        }
    }

    /// The curves decode as a 900x900 PNG, and each panel holds its series' colour (the objective
    /// blue, the eval MSE red, closed-loop success green, the learning rate purple).
    #[test]
    fn three_panels_with_their_series() {
        let lines = vec![line(10, 1.0, None, None), line(20, 0.3, Some(0.2), Some(0.25)), line(30, 0.1, Some(0.05), Some(0.9))];
        let png_bytes = render_curves(&lines).unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (W, 3 * PANEL_H));
        let has = |panel: u32, rgb: [u8; 3]| (panel * PANEL_H..(panel + 1) * PANEL_H).any(|y| (0..W).any(|x| buf[((y * W + x) * 3) as usize..][..3] == rgb));
        assert!(has(0, [31, 119, 180]) && has(0, [214, 39, 40]), "loss panel");
        assert!(has(1, [44, 160, 44]) && !has(0, [44, 160, 44]), "closed-loop panel");
        assert!(has(2, [148, 103, 189]), "learning-rate panel");
        // A run without evaluations still draws (empty closed-loop panel).
        render_curves(&[line(1, 0.5, None, None)]).unwrap();
    }
}
