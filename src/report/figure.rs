//! SVG figures in the style of the thesis (figures 4.2–4.10): per joint, the learned
//! distribution as a filled band (red), and the analytic-model (blue) and learned-model
//! (green) reproductions as mean lines with dashed ±2σ outlines, with a few single rollouts,
//! under a header with the verdict, each run's dist_error and p, and one legend outside the
//! panels; and the online learning curve (figures 4.6/4.8). Sized to be read at page width
//! (about 1000 px): at most two panels side by side.

use super::ReportError;
use crate::eval::{CurvePoint, Evaluation, Run};
use crate::metrics::registry::{CLIPPED, DIVERGED_FRACTION, Metric, PD_SHARE, PRED_ERR_B, PRED_ERR_H, PRED_ERR_YDOT};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

pub(crate) const LEARNED: RGBColor = RGBColor(200, 30, 30);
pub(crate) const ANALYTIC: RGBColor = RGBColor(30, 70, 200);
pub(crate) const MODEL: RGBColor = RGBColor(20, 150, 50);
/// A verdict's colour: yes, no.
const YES: RGBColor = RGBColor(20, 120, 40);
const NO: RGBColor = RGBColor(190, 20, 20);

pub(crate) fn fig_err<E: std::fmt::Display>(e: E) -> ReportError {
    ReportError::Figure(e.to_string())
}

/// Colour of a run: blue for the analytic model, green for a learned one.
fn colour(run: &Run) -> RGBColor {
    if run.model == "analytic" { ANALYTIC } else { MODEL }
}

/// Height of a distribution panel (one joint), pixels.
const JOINT_HEIGHT: u32 = 280;

/// One panel per joint: positions over time, in two columns from four joints on (a 7-joint
/// arm is four rows at page width, not seven), under a header: the title, the verdict
/// (`reproduces` with its p, or why not), the runs' dist_error, p and diverged share, and the
/// legend, which says what the blue "analytic" run is (the baseline: the exact model under
/// the run's law, without PD or clipping), so that no legend covers a band.
pub fn distribution_svg(ev: &Evaluation) -> Result<String, ReportError> {
    let c = &ev.config;
    let title = format!("{}: {} model, {} rollouts", c.system.kind.name(), ev.main.model, c.rollouts.n);
    let across = if ev.dof > 3 { 2 } else { 1 };
    let rows = ev.dof.div_ceil(across);
    let width = if across == 1 { 900 } else { 1200 };
    let runs = drawn(ev);
    let legend = distribution_legend(&runs, c.output.figure_rollouts);
    let legend_h = legend_height(&legend, width - 24, LEGEND_FONT);
    let head = 8 + 30 + 26 + 26 + legend_h;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, head + JOINT_HEIGHT * rows as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let (top, body) = root.split_vertically(head);
        let (verdict, ok) = verdict_line(ev, width - 24, 20);
        top.draw_text(&title, &("sans-serif", 23).into_text_style(&top), (12, 8)).map_err(fig_err)?;
        let style = ("sans-serif", 20).into_font().color(if ok { &YES } else { &NO });
        top.draw_text(&verdict, &style, (12, 38)).map_err(fig_err)?;
        let runs_only: Vec<&Run> = runs.iter().map(|r| r.0).collect();
        top.draw_text(&caption(&runs_only), &("sans-serif", 18).into_text_style(&top), (12, 64)).map_err(fig_err)?;
        legend_strip(&top.margin(90, 0, 12, 12), &legend, LEGEND_FONT)?;
        let grid = body.split_evenly((rows, across));
        for (i, area) in grid.iter().take(ev.dof).enumerate() {
            draw_joint(area, ev, i, &format!("joint {}", i + 1))?;
        }
        root.present().map_err(fig_err)?;
    }
    Ok(svg)
}

/// The runs a distribution panel draws, in drawing order, each with whether it is the
/// analytic baseline beside a learned model (`Evaluation::baseline`).
fn drawn(ev: &Evaluation) -> Vec<(&Run, bool)> {
    ev.baseline.iter().map(|r| (r, true)).chain(std::iter::once((&ev.main, false))).collect()
}

/// `reproduces` of `ev`'s run (docs/verdict.md) with its p-values, or why not: the first
/// failing test in full where it fits in `width` pixels at `font`, else only its numbers
/// (what precedes the reason's explanation); and whether it reproduces.
fn verdict_line(ev: &Evaluation, width: u32, font: u32) -> (String, bool) {
    let m = &ev.main.metrics;
    let corr = m.corr_p_value.map_or(String::new(), |p| format!(", corr p {p:.3}"));
    let p = m.p_value.map_or(String::new(), |p| format!(" (p {p:.3}{corr})"));
    let Some(why) = ev.reproduces().reason else { return (format!("reproduces: yes{p}"), true) };
    // A reason that names a p-value ("dist_error 0.4: p = 0.002 < 0.01 (null q99 0.14)") says p itself.
    let p = if why.contains("p = ") { String::new() } else { p };
    let full = format!("reproduces: no{p}: {why}");
    if text_width(&full, font) <= width as i32 {
        return (full, false);
    }
    let short = why.split(" (").next().unwrap_or(&why);
    let short = if short.contains("p = ") { short } else { short.split(": ").next().unwrap_or(short) };
    (format!("reproduces: no{p}: {short}"), false)
}

/// Font size of a legend strip, pixels.
const LEGEND_FONT: u32 = 17;

/// The distribution figures' legend: the learned ProMP, each of `runs` by its role (none: a
/// grid's runs of several models, by colour), the single rollouts.
fn distribution_legend(runs: &[(&Run, bool)], singles: usize) -> Vec<(Swatch, String)> {
    let mut out = vec![(Swatch::Band(LEARNED), "learned ProMP: ±2σ band, mean (red line, on top)".to_string())];
    if runs.is_empty() {
        out.push((Swatch::Line(ANALYTIC, 7, false), BASELINE_WORDS.to_string()));
        out.push((Swatch::Line(MODEL, 5, false), "the column's learned model (mean; ±2σ dashed)".to_string()));
    } else {
        for (r, baseline) in runs {
            let what = match (baseline, r.model.as_str()) {
                (true, _) => BASELINE_WORDS.to_string(),
                (false, "analytic") => "analytic model, exact dynamics: this run (mean; ±2σ dashed)".to_string(),
                (false, m) => format!("{m} model: this run (mean; ±2σ dashed)"),
            };
            out.push((Swatch::Line(colour(r), if *baseline { 7 } else { 5 }, false), what));
        }
    }
    let grey = Swatch::Line(RGBColor(120, 120, 120), 1, false);
    out.extend((singles > 0).then(|| (grey, format!("single rollouts (first {singles} of each)"))));
    out
}

/// What the blue run beside a learned model is (`Evaluation::baseline`, docs/math.md §9).
const BASELINE_WORDS: &str = "analytic = baseline: exact model, same law, no PD or clipping (mean; ±2σ dashed)";

/// Height of a grid column's head: its title, verdict and one line per drawn run, pixels.
const COLUMN_HEAD: u32 = 90;

/// One column per `(title, evaluation)`, `width` pixels wide, with one panel per joint,
/// `across` columns side by side (the reproduce figures: a variant's two controllers), the
/// rest wrapped below in the same order, each row of columns as deep as its deepest column.
/// Each column is headed by its title, its verdict and its runs' dist_error, p and diverged
/// share; one legend heads the figure, outside every panel.
pub fn distribution_grid_svg(
    columns: &[(String, &Evaluation)],
    across: usize,
    width: u32,
) -> Result<String, ReportError> {
    let across = across.clamp(1, columns.len().max(1));
    let bands: Vec<&[(String, &Evaluation)]> = columns.chunks(across).collect();
    let depth = |b: &[(String, &Evaluation)]| b.iter().map(|(_, ev)| ev.dof).max().unwrap_or(1);
    let heights: Vec<u32> = bands.iter().map(|b| COLUMN_HEAD + JOINT_HEIGHT * depth(b) as u32).collect();
    let singles = columns.first().map_or(0, |(_, ev)| ev.config.output.figure_rollouts);
    let legend = distribution_legend(&[], singles);
    let legend_h = legend_height(&legend, width * across as u32 - 24, LEGEND_FONT) + 8;
    let mut svg = String::new();
    {
        let size = (width * across as u32, legend_h + heights.iter().sum::<u32>());
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let (top, mut rest) = root.split_vertically(legend_h);
        legend_strip(&top.margin(8, 0, 12, 12), &legend, LEGEND_FONT)?;
        for (band, &h) in bands.iter().zip(&heights) {
            let (area, below) = rest.split_vertically(h);
            rest = below;
            for ((title, ev), col) in band.iter().zip(area.split_evenly((1, across))) {
                let (head, body) = col.split_vertically(COLUMN_HEAD);
                column_head(&head, title, ev)?;
                for (i, panel) in body.split_evenly((depth(band), 1)).iter().take(ev.dof).enumerate() {
                    draw_joint(panel, ev, i, &format!("joint {}", i + 1))?;
                }
            }
        }
        root.present().map_err(fig_err)?;
    }
    Ok(svg)
}

/// A grid column's head: `title`, the verdict, and each drawn run's numbers on a line.
fn column_head<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    ev: &Evaluation,
) -> Result<(), ReportError>
where
    DB::ErrorType: 'static,
{
    let (verdict, ok) = verdict_line(ev, area.dim_in_pixel().0 - 24, 16);
    area.draw_text(title, &("sans-serif", 19).into_text_style(area), (12, 8)).map_err(fig_err)?;
    let style = ("sans-serif", 16).into_font().color(if ok { &YES } else { &NO });
    area.draw_text(&verdict, &style, (12, 31)).map_err(fig_err)?;
    for (n, (r, _)) in drawn(ev).iter().enumerate() {
        let text = caption(&[r]);
        let style = ("sans-serif", 16).into_font().color(&colour(r));
        area.draw_text(&text, &style, (12, 50 + 18 * n as i32)).map_err(fig_err)?;
    }
    Ok(())
}

/// Joint `i` of `ev` on `area`: the learned band, single rollouts, the reproductions' lines,
/// and the learned mean on top of them.
fn draw_joint<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    ev: &Evaluation,
    i: usize,
    title: &str,
) -> Result<(), ReportError>
where
    DB::ErrorType: 'static,
{
    let d = ev.dof;
    let times = &ev.times;
    let t_end = times[times.len() - 1];
    let runs = drawn(ev);
    let n_single = ev.config.output.figure_rollouts;
    let band = |mean: &[Vec<f64>], std: &[Vec<f64>], sign: f64| -> Vec<(f64, f64)> {
        times.iter().enumerate().map(|(k, &t)| (t, mean[k][i] + sign * 2.0 * std[k][i])).collect()
    };
    // y range from the learned band, widened to include reproduced bands (finite only).
    let (lo, hi) = std::iter::once((&ev.learned_mean, &ev.learned_std))
        .chain(runs.iter().map(|r| (&r.0.metrics.mean, &r.0.metrics.std)))
        .flat_map(|(m, s)| (0..times.len()).flat_map(move |k| [m[k][i] - 2.0 * s[k][i], m[k][i] + 2.0 * s[k][i]]))
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (-1.0, 1.0) };
    let pad = 0.1 * (hi - lo).max(1e-3);
    let (lo, hi) = (lo - pad, hi + pad);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .margin_right(24)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(fig_err)?;
    let (xd, yd) = (tick_decimals(0.0, t_end, TICKS), tick_decimals(lo, hi, TICKS));
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .label_style(("sans-serif", 17))
        .axis_desc_style(("sans-serif", 17))
        .x_labels(TICKS)
        .y_labels(TICKS)
        .x_label_formatter(&|x| tick_text(*x, xd))
        .y_label_formatter(&|y| tick_text(*y, yd))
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
    for (r, _) in &runs {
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
    for (n, (r, _)) in runs.iter().enumerate() {
        let c = colour(r);
        // Later runs are drawn thinner and with shorter dashes, on top of the earlier ones.
        let (width, dash) = if n == 0 { (7, (10, 6)) } else { (5, (4, 4)) };
        for sign in [1.0, -1.0] {
            let edge: Vec<(f64, f64)> =
                band(&r.metrics.mean, &r.metrics.std, sign).into_iter().filter(|p| p.1.is_finite()).collect();
            let style = ShapeStyle { color: c.to_rgba(), filled: false, stroke_width: 2 };
            chart.draw_series(DashedLineSeries::new(edge, dash.0, dash.1, style)).map_err(fig_err)?;
        }
        chart.draw_series(LineSeries::new(line(&r.metrics.mean), c.stroke_width(width))).map_err(fig_err)?;
    }
    // The learned mean last, on a white edge: visible inside the reproductions' mean lines
    // where they meet it (which is where a run reproduces the ProMP).
    chart.draw_series(LineSeries::new(line(&ev.learned_mean), WHITE.stroke_width(3))).map_err(fig_err)?;
    chart.draw_series(LineSeries::new(line(&ev.learned_mean), LEARNED.stroke_width(2))).map_err(fig_err)?;
    Ok(())
}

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

/// Units of the metrics whose registry title has none (docs/math.md §9): every one is a
/// ratio, and the axis says of what.
static UNITS: [(&Metric, &str); 6] = [
    (&DIVERGED_FRACTION, "share of rollouts"),
    (&PD_SHARE, "share of ‖u‖"),
    (&CLIPPED, "relative change of u_MB"),
    (&PRED_ERR_YDOT, "relative"),
    (&PRED_ERR_B, "relative"),
    (&PRED_ERR_H, "relative"),
];

/// A metric's y-axis label: its registry title, and its unit where the title has none.
pub(crate) fn axis_label(m: &Metric) -> String {
    UNITS.iter().find(|(u, _)| u.name == m.name).map_or(m.title.to_string(), |(_, u)| format!("{} [{u}]", m.title))
}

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
            let series = vec![("per batch of rollouts (this online run)".to_string(), MODEL, pts)];
            Panel { title: m.title.to_string(), y_desc: axis_label(m), series }
        })
        .collect();
    bands_svg(&[panels], (400, 360))
}

/// One panel of bands: its title, y-axis label (with unit) and `(label, colour, points)`
/// per series.
pub(crate) struct Panel {
    pub title: String,
    pub y_desc: String,
    pub series: Vec<(String, RGBColor, Band)>,
}

/// A grid of panels (`rows` of equal length), each `size` pixels, under one legend (the
/// first panel's series: every panel has the same): per series its mean over executed
/// rollouts and, where the sd is not zero, the mean ± sd band (clipped at 0: the metrics
/// are ratios). The x axis counts rollouts: integer ticks.
pub(crate) fn bands_svg(rows: &[Vec<Panel>], size: (u32, u32)) -> Result<String, ReportError> {
    let cols = rows.first().map_or(1, |r| r.len().max(1));
    let first = rows.first().and_then(|r| r.first());
    let mut legend: Vec<(Swatch, String)> =
        first.map_or(vec![], |p| p.series.iter().map(|(l, c, _)| (Swatch::Line(*c, 2, false), l.clone())).collect());
    if rows.iter().flatten().flat_map(|p| &p.series).any(|s| s.2.iter().any(|&(_, _, sd)| sd > 0.0)) {
        legend.push((Swatch::Band(RGBColor(110, 110, 110)), "shaded: mean ± 1 sd (clipped at 0)".into()));
    }
    let width = size.0 * cols as u32;
    let legend_h = legend_height(&legend, width - 24, LEGEND_FONT) + 8;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, legend_h + size.1 * rows.len().max(1) as u32))
            .into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let (top, body) = root.split_vertically(legend_h);
        legend_strip(&top.margin(8, 0, 12, 12), &legend, LEGEND_FONT)?;
        let grid = body.split_evenly((rows.len().max(1), cols));
        for (area, panel) in grid.iter().zip(rows.iter().flatten()) {
            let pts = panel.series.iter().flat_map(|s| s.2.iter());
            let x_max = pts.clone().map(|p| p.0).fold(1.0, f64::max);
            let hi = pts.map(|p| p.1 + p.2).filter(|v| v.is_finite()).fold(0.0, f64::max) * 1.1;
            let hi = if hi > 0.0 { hi } else { 1.0 };
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, ("sans-serif", 20))
                .margin(10)
                .margin_right(26)
                .x_label_area_size(50)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..x_max, 0.0..hi)
                .map_err(fig_err)?;
            let yd = tick_decimals(0.0, hi, TICKS);
            chart
                .configure_mesh()
                .light_line_style(TRANSPARENT)
                .label_style(("sans-serif", 17))
                .axis_desc_style(("sans-serif", 17))
                .x_labels(TICKS.min(x_max as usize + 1))
                .y_labels(TICKS)
                .x_label_formatter(&|x| count_text(*x))
                .y_label_formatter(&|y| tick_text(*y, yd))
                .x_desc("rollouts executed")
                .y_desc(&panel.y_desc)
                .draw()
                .map_err(fig_err)?;
            for (_, c, p) in &panel.series {
                let mut poly: Vec<(f64, f64)> = p.iter().map(|&(x, m, s)| (x, m + s)).collect();
                poly.extend(p.iter().rev().map(|&(x, m, s)| (x, (m - s).max(0.0))));
                if p.iter().any(|&(_, _, s)| s > 0.0) {
                    chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.18)))).map_err(fig_err)?;
                }
                let line = LineSeries::new(p.iter().map(|&(x, m, _)| (x, m)), c.stroke_width(2));
                chart.draw_series(line).map_err(fig_err)?;
            }
        }
        root.present().map_err(fig_err)?;
    }
    Ok(svg)
}

/// Value ticks per axis (at most: plotters picks round values).
pub(crate) const TICKS: usize = 8;

/// Decimals for the ticks of an axis over `lo..hi` with at most `n` of them (where plotters
/// puts them): the fewest that write every tick exactly, so that an axis of values near
/// 0.001 does not read "0.0" at every tick; at most 6.
pub(crate) fn tick_decimals(lo: f64, hi: f64, n: usize) -> usize {
    let ticks = RangedCoordf64::from(lo..hi).key_points(n);
    let tol = 1e-6 * (hi - lo).abs().max(f64::MIN_POSITIVE);
    (0..=6)
        .find(|&d| {
            let s = 10f64.powi(d as i32);
            ticks.iter().all(|t| ((t * s).round() / s - t).abs() <= tol)
        })
        .unwrap_or(6)
}

/// A tick's text with `d` decimals; zero without a sign.
pub(crate) fn tick_text(v: f64, d: usize) -> String {
    let s = format!("{v:.d$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') { s.trim_start_matches('-').into() } else { s }
}

/// A tick of a count axis (rollouts): the integer, or nothing between integers.
pub(crate) fn count_text(x: f64) -> String {
    if (x - x.round()).abs() < 1e-6 { format!("{:.0}", x.round()) } else { String::new() }
}

/// What a legend entry's swatch shows.
#[derive(Clone, Copy)]
pub(crate) enum Swatch {
    /// A line of this colour and width, dashed or not.
    Line(RGBColor, u32, bool),
    /// A translucent band of this colour.
    Band(RGBColor),
    /// A dot on a vertical bar: a mean ± sd.
    Bar(RGBColor),
}

/// Swatch width and the gaps after it and after an entry, pixels.
const SWATCH: i32 = 28;
const GAP: i32 = 8;
const ENTRY_GAP: i32 = 24;

/// Estimated width of `text` at plotters' font size `font` (the SVG backend has no font
/// metrics; plotters writes `font / 1.24` px, a sans-serif character is about 0.58 em).
pub(crate) fn text_width(text: &str, font: u32) -> i32 {
    (text.chars().count() as f64 * font as f64 / 1.24 * 0.58).ceil() as i32
}

/// The entries of each legend row, left to right, wrapped at `width` pixels.
fn legend_rows(entries: &[(Swatch, String)], width: u32, font: u32) -> Vec<Vec<usize>> {
    let mut rows: Vec<Vec<usize>> = vec![];
    let mut x = 0;
    for (i, (_, text)) in entries.iter().enumerate() {
        let w = SWATCH + GAP + text_width(text, font);
        if rows.is_empty() || (x > 0 && x + w > width as i32) {
            rows.push(vec![]);
            x = 0;
        }
        // A row was pushed above whenever there was none.
        rows.last_mut().expect("a row").push(i);
        x += w + ENTRY_GAP;
    }
    rows
}

/// Height of a legend strip of `entries` wrapped at `width`, pixels.
pub(crate) fn legend_height(entries: &[(Swatch, String)], width: u32, font: u32) -> u32 {
    legend_rows(entries, width, font).len() as u32 * (font + 8)
}

/// A legend outside the panels: `entries` in rows across `area` (from its top left).
pub(crate) fn legend_strip<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(Swatch, String)],
    font: u32,
) -> Result<(), ReportError>
where
    DB::ErrorType: 'static,
{
    let row_h = font as i32 + 8;
    for (r, row) in legend_rows(entries, area.dim_in_pixel().0, font).iter().enumerate() {
        let (mut x, y) = (0, r as i32 * row_h);
        let mid = y + font as i32 / 2 + 1;
        for &i in row {
            let (swatch, text) = &entries[i];
            match *swatch {
                Swatch::Line(c, w, dashed) => {
                    let step = if dashed { 7 } else { SWATCH };
                    for s in (0..SWATCH).step_by(step as usize * if dashed { 2 } else { 1 }) {
                        let seg = vec![(x + s, mid), (x + (s + step).min(SWATCH), mid)];
                        area.draw(&PathElement::new(seg, c.stroke_width(w))).map_err(fig_err)?;
                    }
                }
                Swatch::Band(c) => {
                    let rect = Rectangle::new([(x, mid - 6), (x + SWATCH, mid + 6)], c.mix(0.35).filled());
                    area.draw(&rect).map_err(fig_err)?;
                }
                Swatch::Bar(c) => {
                    let bar =
                        PathElement::new(vec![(x + SWATCH / 2, mid - 8), (x + SWATCH / 2, mid + 8)], c.stroke_width(2));
                    area.draw(&bar).map_err(fig_err)?;
                    area.draw(&Circle::new((x + SWATCH / 2, mid), 3, c.filled())).map_err(fig_err)?;
                }
            }
            let style = ("sans-serif", font).into_text_style(area);
            area.draw_text(text, &style, (x + SWATCH + GAP, y)).map_err(fig_err)?;
            x += SWATCH + GAP + text_width(text, font) + ENTRY_GAP;
        }
    }
    Ok(())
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
        let (verdict, ok) = super::verdict_line(&ev, 10_000, 20);
        assert_eq!(ok, ev.reproduces().reproduces);
        assert!(svg.contains(&verdict) && verdict.starts_with("reproduces: "), "{verdict}");
        assert!(svg.contains(super::BASELINE_WORDS), "the legend says what the blue run is");
    }

    /// The ticks show the data's scale (no axis of 0.0001-sized values reading "0.0" at every
    /// tick, no "-0.0"), and the learning curve's rollout axis is ticked in integers, with the
    /// metrics' units on the y axes.
    #[test]
    fn ticks_show_the_scale_and_count_rollouts_in_integers() {
        use plotters::coord::ranged1d::Ranged;
        let d = super::tick_decimals(0.0, 0.00045, super::TICKS);
        let texts: Vec<String> = plotters::coord::types::RangedCoordf64::from(0.0..0.00045)
            .key_points(super::TICKS)
            .iter()
            .map(|&t| super::tick_text(t, d))
            .collect();
        assert!(texts.len() > 2 && texts.windows(2).all(|w| w[0] != w[1]), "{texts:?}");
        assert_eq!((super::tick_text(-0.00001, 1), super::count_text(12.5)), ("0.0".into(), String::new()));
        let curve: Vec<crate::eval::CurvePoint> = (1..=40)
            .map(|k| {
                let mut metrics = crate::metrics::RunMetrics::of_steps(&Default::default(), 5, 0);
                (metrics.pred_err_ydot, metrics.pd_share, metrics.clipped) =
                    (Some(0.1 / k as f64), Some(0.05), Some(1e-4 * (k % 3) as f64));
                crate::eval::CurvePoint { batch: k - 1, rollouts_done: 5 * k, model_samples: 0, metrics }
            })
            .collect();
        let svg = super::learning_curve_svg(&curve).unwrap();
        assert!(svg.contains("PD share [share of ‖u‖]") && svg.contains("prediction error of ẏ [relative]"));
        let texts: Vec<&str> = svg.split("</text>").filter_map(|t| t.rsplit('>').next()).map(str::trim).collect();
        let count_like = |t: &&str| t.strip_suffix(".0").is_some_and(|n| n.parse::<u32>().is_ok_and(|n| n >= 1));
        assert!(texts.contains(&"200") && !texts.iter().any(count_like), "integer rollout ticks: {texts:?}");
        let scale = |t: &&str| t.starts_with("0.000") && t.trim_matches(['0', '.']).len() == 1;
        assert!(texts.iter().any(scale), "the clipped axis shows its scale: {texts:?}");
    }
}
