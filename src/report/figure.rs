//! SVG figures in the style of the thesis (figures 4.2–4.10): per joint, the learned
//! distribution as a filled band (red), and the analytic-model (blue) and learned-model
//! (green) reproductions as mean lines with dashed ±2σ outlines, with a few single rollouts
//! and a caption line of each run's dist_error and p; and the online learning curve (figures
//! 4.6/4.8).

use super::ReportError;
use crate::eval::{CurvePoint, Evaluation, Run};
use crate::metrics::registry::{CLIPPED, Metric, PD_SHARE, PRED_ERR_YDOT};
use plotters::prelude::*;

pub(crate) const LEARNED: RGBColor = RGBColor(200, 30, 30);
pub(crate) const ANALYTIC: RGBColor = RGBColor(30, 70, 200);
pub(crate) const MODEL: RGBColor = RGBColor(20, 150, 50);

pub(crate) fn fig_err<E: std::fmt::Display>(e: E) -> ReportError {
    ReportError::Figure(e.to_string())
}

/// Colour of a run: blue for the analytic model, green for a learned one.
fn colour(run: &Run) -> RGBColor {
    if run.model == "analytic" { ANALYTIC } else { MODEL }
}

/// One panel per joint: positions over time, in two columns from four joints on (a 7-joint
/// arm is four rows at page width, not seven), under one header line with the runs'
/// dist_error, p and diverged share, and one legend (in the first panel).
pub fn distribution_svg(ev: &Evaluation) -> Result<String, ReportError> {
    let title = format!("{} ({} rollouts)", ev.config.system.kind.name(), ev.config.rollouts.n);
    let across = if ev.dof > 3 { 2 } else { 1 };
    let rows = ev.dof.div_ceil(across);
    let mut svg = String::new();
    {
        let size = (if across == 1 { 900 } else { 1200 }, HEADER_HEIGHT + 300 * rows as u32);
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let (top, body) = root.split_vertically(HEADER_HEIGHT);
        let runs: Vec<&Run> = ev.baseline.iter().chain(std::iter::once(&ev.main)).collect();
        let header = format!("{title}. {}", caption(&runs));
        top.draw_text(&header, &("sans-serif", 20).into_text_style(&top), (12, 8)).map_err(fig_err)?;
        let grid = body.split_evenly((rows, across));
        for (i, area) in grid.iter().take(ev.dof).enumerate() {
            draw_joint(area, ev, i, &JointPanel { title: format!("joint {}", i + 1), caption: false, legend: i == 0 })?;
        }
        root.present().map_err(fig_err)?;
    }
    Ok(svg)
}

/// Height of [`distribution_svg`]'s header line, pixels.
const HEADER_HEIGHT: u32 = 36;

/// Most `(title, evaluation)` columns side by side; more wrap onto further rows.
const MAX_COLUMNS: usize = 4;

/// One column per `(title, evaluation)`, `width` pixels wide, with one panel per joint; at
/// most four columns side by side (`MAX_COLUMNS`), the rest wrapped below in the same order.
/// Each column's caption line (its runs' dist_error, p and diverged share) heads its first
/// joint; the legend is drawn once, in the first panel.
pub fn distribution_grid_svg(columns: &[(String, &Evaluation)], width: u32) -> Result<String, ReportError> {
    let joints = columns.iter().map(|(_, ev)| ev.dof).max().unwrap_or(1);
    let across = columns.len().clamp(1, MAX_COLUMNS);
    let bands = columns.len().div_ceil(across).max(1);
    let rows = joints * bands;
    let mut svg = String::new();
    {
        let size = (width * across as u32, 320 * rows as u32);
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let grid = root.split_evenly((rows, across));
        for (c, (title, ev)) in columns.iter().enumerate() {
            let (band, col) = (c / across, c % across);
            for i in 0..ev.dof {
                let panel = JointPanel {
                    title: format!("joint {} — {title}", i + 1),
                    caption: i == 0,
                    legend: c == 0 && i == 0,
                };
                draw_joint(&grid[(band * joints + i) * across + col], ev, i, &panel)?;
            }
        }
        root.present().map_err(fig_err)?;
    }
    Ok(svg)
}

/// What one joint's panel carries besides its curves.
struct JointPanel {
    title: String,
    /// The runs' caption line above the chart.
    caption: bool,
    legend: bool,
}

/// Joint `i` of `ev` on `area`: the learned band, single rollouts and the reproductions'
/// lines, with the caption line and the legend where `panel` asks for them.
fn draw_joint<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    ev: &Evaluation,
    i: usize,
    panel: &JointPanel,
) -> Result<(), ReportError>
where
    DB::ErrorType: 'static,
{
    let d = ev.dof;
    let times = &ev.times;
    let t_end = times[times.len() - 1];
    let runs: Vec<&Run> = ev.baseline.iter().chain(std::iter::once(&ev.main)).collect();
    let n_single = ev.config.output.figure_rollouts;
    let band = |mean: &[Vec<f64>], std: &[Vec<f64>], sign: f64| -> Vec<(f64, f64)> {
        times.iter().enumerate().map(|(k, &t)| (t, mean[k][i] + sign * 2.0 * std[k][i])).collect()
    };
    // y range from the learned band, widened to include reproduced bands (finite only).
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut widen = |v: f64| {
        if v.is_finite() {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    };
    for (m, s) in std::iter::once((&ev.learned_mean, &ev.learned_std))
        .chain(runs.iter().map(|r| (&r.metrics.mean, &r.metrics.std)))
    {
        for k in 0..times.len() {
            widen(m[k][i] - 2.0 * s[k][i]);
            widen(m[k][i] + 2.0 * s[k][i]);
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (-1.0, 1.0);
    }
    let pad = 0.1 * (hi - lo).max(1e-3);
    let (lo, hi) = (lo - pad, hi + pad);
    let (top, area) = area.split_vertically(if panel.caption { CAPTION_HEIGHT } else { 0 });
    if panel.caption {
        top.draw_text(&caption(&runs), &("sans-serif", 16).into_text_style(&top), (60, 6)).map_err(fig_err)?;
    }
    let mut chart = ChartBuilder::on(&area)
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(fig_err)?;
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .label_style(("sans-serif", 15))
        .x_desc("t [s]")
        .y_desc(format!("q{} [rad]", i + 1))
        .draw()
        .map_err(fig_err)?;

    let line = |mean: &[Vec<f64>]| -> Vec<(f64, f64)> {
        times.iter().enumerate().map(|(k, &t)| (t, mean[k][i])).filter(|p| p.1.is_finite()).collect()
    };
    // The learned ProMP is the one filled band. The reproductions are lines over it, each in
    // its own colour and dash, so that where they coincide with the band or with each other
    // every one stays visible (three translucent fills blend to grey there).
    let mut poly = band(&ev.learned_mean, &ev.learned_std, 1.0);
    poly.extend(band(&ev.learned_mean, &ev.learned_std, -1.0).into_iter().rev());
    poly.retain(|p| p.1.is_finite());
    chart.draw_series(std::iter::once(Polygon::new(poly, LEARNED.mix(0.18)))).map_err(fig_err)?;
    // A few single rollouts, faint, under the lines that summarise them.
    for r in &runs {
        let c = colour(r);
        for tr in r.trajectories.iter().take(n_single) {
            let pts = times
                .iter()
                .enumerate()
                .map(|(k, &t)| (t, tr.states[k * 2 * d + 2 * i]))
                .filter(|p| p.1.is_finite() && p.1 >= lo && p.1 <= hi);
            chart.draw_series(LineSeries::new(pts, c.mix(0.35).stroke_width(1))).map_err(fig_err)?;
        }
    }
    for (n, r) in runs.iter().enumerate() {
        let c = colour(r);
        // Later runs are drawn thinner and with shorter dashes, on top of the earlier ones.
        let (width, dash) = if n == 0 { (5, (10, 6)) } else { (3, (4, 4)) };
        for sign in [1.0, -1.0] {
            let edge: Vec<(f64, f64)> =
                band(&r.metrics.mean, &r.metrics.std, sign).into_iter().filter(|p| p.1.is_finite()).collect();
            let style = ShapeStyle { color: c.to_rgba(), filled: false, stroke_width: 2 };
            chart.draw_series(DashedLineSeries::new(edge, dash.0, dash.1, style)).map_err(fig_err)?;
        }
        let label = format!("{} model (mean, ±2σ dashed)", r.model);
        chart
            .draw_series(LineSeries::new(line(&r.metrics.mean), c.stroke_width(width)))
            .map_err(fig_err)?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(width)));
    }
    // The learned mean last and thinnest: inside the reproductions' mean lines where they meet it.
    chart
        .draw_series(LineSeries::new(line(&ev.learned_mean), LEARNED.stroke_width(1)))
        .map_err(fig_err)?
        .label("learned ProMP (mean, ±2σ band)")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], LEARNED.mix(0.4).filled()));
    if panel.legend {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(fig_err)?;
    }
    Ok(())
}

/// Height of a distribution panel's caption line (the runs' dist_error and p), pixels.
const CAPTION_HEIGHT: u32 = 22;

/// One line: each run's `dist_error` and `p_value` against the learned distribution, and
/// its diverged share (the bands and lines describe the rollouts that did not diverge).
fn caption(runs: &[&Run]) -> String {
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3}"));
    let parts: Vec<String> = runs
        .iter()
        .map(|r| {
            let m = &r.metrics;
            let diverged = format!("{:.0} %", 100.0 * m.diverged_fraction);
            format!("{}: dist_error {}, p {}, diverged {diverged}", r.model, f(m.dist_error), f(m.p_value))
        })
        .collect();
    parts.join("; ")
}

/// A band's `(rollouts executed, mean, sd)` per batch.
pub(crate) type Band = Vec<(f64, f64, f64)>;

/// The panels of a learning curve (thesis figures 4.6, 4.8), in order.
pub(crate) const CURVE_PANELS: [&Metric; 3] = [&PRED_ERR_YDOT, &PD_SHARE, &CLIPPED];

/// The learning curve's panels (`pred_err_ydot`, `pd_share`, `clipped`) over the batches
/// of one online run.
pub fn learning_curve_svg(curve: &[CurvePoint]) -> Result<String, ReportError> {
    let panels = CURVE_PANELS
        .iter()
        .map(|m| {
            let pts: Band = curve
                .iter()
                .filter_map(|p| (m.get)(&p.metrics).filter(|v| v.is_finite()).map(|v| (p.rollouts_done as f64, v, 0.0)))
                .collect();
            Panel { title: m.title.to_string(), series: vec![("per batch".to_string(), MODEL, pts)] }
        })
        .collect();
    bands_svg(&[panels], (400, 360))
}

/// One panel of bands: its title and `(label, colour, points)` per series.
pub(crate) struct Panel {
    pub title: String,
    pub series: Vec<(String, RGBColor, Band)>,
}

/// A grid of panels (`rows` of equal length), each `size` pixels: per series its mean over
/// executed rollouts and, where the sd is not zero, the mean ± sd band.
pub(crate) fn bands_svg(rows: &[Vec<Panel>], size: (u32, u32)) -> Result<String, ReportError> {
    let cols = rows.first().map_or(1, |r| r.len().max(1));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (size.0 * cols as u32, size.1 * rows.len().max(1) as u32))
            .into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let grid = root.split_evenly((rows.len().max(1), cols));
        for (area, panel) in grid.iter().zip(rows.iter().flatten()) {
            let pts = panel.series.iter().flat_map(|s| s.2.iter());
            let x_max = pts.clone().map(|p| p.0).fold(1.0, f64::max);
            let hi = pts.map(|p| p.1 + p.2).filter(|v| v.is_finite()).fold(1e-6, f64::max) * 1.1;
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, ("sans-serif", 17))
                .margin(12)
                .x_label_area_size(35)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..x_max, 0.0..hi)
                .map_err(fig_err)?;
            chart.configure_mesh().x_desc("executed rollouts").draw().map_err(fig_err)?;
            for (label, c, p) in &panel.series {
                let c = *c;
                let mut poly: Vec<(f64, f64)> = p.iter().map(|&(x, m, s)| (x, m + s)).collect();
                poly.extend(p.iter().rev().map(|&(x, m, s)| (x, (m - s).max(0.0))));
                if p.iter().any(|&(_, _, s)| s > 0.0) {
                    chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.18)))).map_err(fig_err)?;
                }
                chart
                    .draw_series(LineSeries::new(p.iter().map(|&(x, m, _)| (x, m)), c.stroke_width(2)))
                    .map_err(fig_err)?
                    .label(label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(fig_err)?;
        }
        root.present().map_err(fig_err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use crate::config::{Config, ModelKind, SystemKind};
    use crate::eval::{Engines, Silent};

    /// One filled band per panel (the learned ProMP's): the reproductions are lines, so that
    /// where the bands coincide each stays visible; and the header gives the runs'
    /// dist_error, p and diverged share, once.
    #[test]
    fn only_the_learned_distribution_is_a_filled_band() {
        let mut c = Config::embedded();
        (c.system.kind, c.model.kind, c.rollouts.n, c.output.csv_rollouts) =
            (SystemKind::Linear, ModelKind::Weighted, 20, 5);
        let ev = crate::tasks::run(&c, Engines::Configured, &Silent).unwrap();
        let svg = super::distribution_svg(&ev).unwrap();
        let (model, baseline) = (&ev.main.metrics, &ev.baseline.as_ref().unwrap().metrics);
        assert_eq!(svg.matches("<polygon").count(), ev.dof, "one band per joint");
        assert!(svg.contains(&format!(
            "fill=\"#{:02X}{:02X}{:02X}\"",
            super::LEARNED.0,
            super::LEARNED.1,
            super::LEARNED.2
        )));
        let caption = format!(
            "analytic: dist_error {:.3}, p {:.3}, diverged 0 %; weighted: dist_error {:.3}, p {:.3}, diverged 0 %",
            baseline.dist_error.unwrap(),
            baseline.p_value.unwrap(),
            model.dist_error.unwrap(),
            model.p_value.unwrap()
        );
        assert_eq!(svg.matches(&caption).count(), 1, "{caption}");
    }
}
