//! One SVG per thesis figure, in the thesis' colours: the distribution figures show, per
//! variant and controller, the first seed's run (the learned band red, the analytic and the
//! learned model's reproductions blue and green lines with dashed ±2σ outlines,
//! [`crate::report::figure`]); the learning curves are mean ± sd bands over the
//! demonstration sets.

use super::{ArmResult, ExperimentResult, FigureKind};
use crate::metrics::registry::{Metric, PRED_ERR_B, PRED_ERR_H, PRED_ERR_YDOT};
use crate::report::ReportError;
use crate::report::figure::{ANALYTIC, Band, CURVE_PANELS, MODEL, Panel, axis_label, bands_svg, distribution_grid_svg};
use plotters::prelude::*;

/// The thesis' cyan of figure 5.1's ẏ error.
const CYAN: RGBColor = RGBColor(0, 170, 190);
/// The project's controller where both arms share a panel.
const BEST: RGBColor = RGBColor(150, 60, 170);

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
            // A variant's two controllers side by side, one variant a row: two panels across
            // are readable at page width.
            distribution_grid_svg(&columns, 2, 560)
        }
        FigureKind::LearningCurve => {
            let arms: Vec<(&ArmResult, RGBColor)> = vec![(&variants[0].thesis, MODEL), (&variants[0].best, BEST)];
            let rows: Vec<Vec<Panel>> = vec![
                CURVE_PANELS
                    .iter()
                    .map(|m| Panel {
                        title: m.title.to_string(),
                        y_desc: axis_label(m),
                        series: arms
                            .iter()
                            .map(|&(a, c)| (format!("{} (mean over demonstration sets)", a.arm.name()), c, band(a, m)))
                            .collect(),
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
                        let s: [(RGBColor, &Metric); 3] =
                            [(CYAN, &PRED_ERR_YDOT), (ANALYTIC, &PRED_ERR_B), (MODEL, &PRED_ERR_H)];
                        Panel {
                            title: format!("{}, {}", v.variant.label, a.arm.name()),
                            y_desc: "prediction error [relative]".to_string(),
                            series: s
                                .iter()
                                .map(|&(c, m)| (format!("{} (mean over demonstration sets)", m.title), c, band(a, m)))
                                .collect(),
                        }
                    })
                    .collect();
                rows.push(row);
            }
            bands_svg(&rows, (560, 360))
        }
    }
}

/// `(rollouts executed, mean, sd)` of metric `m` per batch.
fn band(arm: &ArmResult, m: &Metric) -> Band {
    arm.curve
        .points
        .iter()
        .map(|p| (p.rollouts_done as f64, p.metrics.get(m)))
        .filter(|(_, s)| s.n > 0)
        .map(|(x, s)| (x, s.mean, s.sd))
        .collect()
}
