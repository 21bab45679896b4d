//! One SVG per thesis figure, in the thesis' colours: the distribution figures show, per
//! variant and controller, the first seed's run (learned red, analytic blue, learned model
//! green); the learning curves are mean ± sd bands over the demonstration sets.

use super::{ArmResult, CurveStat, ExperimentResult, FigureKind, Stat};
use crate::report::ReportError;
use crate::report::figure::{ANALYTIC, MODEL, distribution_grid_svg, fig_err};
use plotters::prelude::*;

/// The thesis' cyan of figure 5.1's ẏ error.
const CYAN: RGBColor = RGBColor(0, 170, 190);
/// The project's controller where both arms share a panel.
const BEST: RGBColor = RGBColor(150, 60, 170);

/// What a band shows of a curve's batch.
type Get = fn(&CurveStat) -> Stat;
/// A band's `(rollouts executed, mean, sd)` per batch.
type Band = Vec<(f64, f64, f64)>;

/// The figure of one experiment.
pub fn svg(result: &ExperimentResult) -> Result<String, ReportError> {
    let variants = &result.measured.variants;
    match result.experiment.figure {
        FigureKind::Distribution => {
            let mut columns = Vec::new();
            for v in variants {
                for arm in v.arms() {
                    if let Some(run) = arm.runs.first() {
                        let title = format!("{}, {}, seed {}", v.variant.label, arm.arm.name(), run.seed);
                        columns.push((title, &run.evaluation));
                    }
                }
            }
            distribution_grid_svg(&columns, 560)
        }
        FigureKind::LearningCurve => {
            let arms: Vec<(&ArmResult, RGBColor)> = vec![(&variants[0].thesis, MODEL), (&variants[0].best, BEST)];
            let panels: [(&str, Get); 3] =
                [("prediction error of ẏ", |p| p.ydot), ("PD share", |p| p.pd_share), ("clipped", |p| p.clipped)];
            let rows: Vec<Vec<Panel>> = vec![
                panels
                    .iter()
                    .map(|&(title, get)| Panel {
                        title: title.to_string(),
                        series: arms.iter().map(|&(a, c)| (a.arm.name().to_string(), c, band(a, get))).collect(),
                    })
                    .collect(),
            ];
            bands_svg(&rows, (420, 380))
        }
        FigureKind::PredictionErrors => {
            let mut rows = Vec::new();
            for arm in super::Arm::BOTH {
                let row = variants
                    .iter()
                    .map(|v| {
                        let a = if arm == super::Arm::Thesis { &v.thesis } else { &v.best };
                        let s: [(&str, RGBColor, Get); 3] =
                            [("ẏ", CYAN, |p| p.ydot), ("B", ANALYTIC, |p| p.b), ("h", MODEL, |p| p.h)];
                        Panel {
                            title: format!("{}, {}", v.variant.label, a.arm.name()),
                            series: s.iter().map(|&(n, c, get)| (n.to_string(), c, band(a, get))).collect(),
                        }
                    })
                    .collect();
                rows.push(row);
            }
            bands_svg(&rows, (560, 360))
        }
    }
}

/// `(rollouts executed, mean, sd)` per batch.
fn band(arm: &ArmResult, get: Get) -> Band {
    arm.curve
        .points
        .iter()
        .map(|p| (p.rollouts_done as f64, get(p)))
        .filter(|(_, s)| s.n > 0)
        .map(|(x, s)| (x, s.mean, s.sd))
        .collect()
}

/// One panel of bands: its title and `(label, colour, points)` per series.
struct Panel {
    title: String,
    series: Vec<(String, RGBColor, Band)>,
}

/// A grid of panels (`rows` of equal length), each `size` pixels, of mean ± sd bands.
fn bands_svg(rows: &[Vec<Panel>], size: (u32, u32)) -> Result<String, ReportError> {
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
                chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.18)))).map_err(fig_err)?;
                chart
                    .draw_series(LineSeries::new(p.iter().map(|&(x, m, _)| (x, m)), c.stroke_width(2)))
                    .map_err(fig_err)?
                    .label(format!("{label} (mean ± sd)"))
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
