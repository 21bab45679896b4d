//! One SVG per thesis figure, in the thesis' colours: the distribution figures show, per
//! variant and controller, the first seed's run (learned red, analytic blue, learned model
//! green); the learning curves are mean ± sd bands over the demonstration sets.

use super::{ArmResult, CurveStat, ExperimentResult, FigureKind, Stat};
use crate::report::ReportError;
use crate::report::figure::{ANALYTIC, Band, MODEL, Panel, bands_svg, distribution_grid_svg};
use plotters::prelude::*;

/// The thesis' cyan of figure 5.1's ẏ error.
const CYAN: RGBColor = RGBColor(0, 170, 190);
/// The project's controller where both arms share a panel.
const BEST: RGBColor = RGBColor(150, 60, 170);

/// What a band shows of a curve's batch.
type Get = fn(&CurveStat) -> Stat;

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
                        series: arms
                            .iter()
                            .map(|&(a, c)| (format!("{} (mean ± sd)", a.arm.name()), c, band(a, get)))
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
                        let s: [(&str, RGBColor, Get); 3] =
                            [("ẏ", CYAN, |p| p.ydot), ("B", ANALYTIC, |p| p.b), ("h", MODEL, |p| p.h)];
                        Panel {
                            title: format!("{}, {}", v.variant.label, a.arm.name()),
                            series: s
                                .iter()
                                .map(|&(n, c, get)| (format!("{n} (mean ± sd)"), c, band(a, get)))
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
