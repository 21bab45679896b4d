//! `bench --plot DIR`: how throughput scales, as curves users can look at.
//!
//! Three sets of runs, each on every engine asked for, with the bench's controller setting:
//! - **rollouts**: the bench's system and model at each of `--rollouts`;
//! - **links**: chains of 1, 2, 4 and 8 uniform rods (1 kg, 1 m, the quad pendulum's) at
//!   [`LINK_ROLLOUTS`] rollouts, analytic model;
//! - **stored samples**: the weighted model on the double pendulum learned from
//!   [`SAMPLE_DEMOS`] demonstrations (300 samples each) at [`SAMPLE_ROLLOUTS`] rollouts,
//!   always under the controller (open loop never queries the model).
//!
//! Written to `DIR`: `rollouts.svg`, `links.svg`, `samples.svg` (rollout-steps/s on log
//! axes, one line per engine) and `scaling.json` (every point). A reference rate measured
//! elsewhere (MuJoCo's `rollout` by `benches/compare_mujoco.py`) can be drawn on the
//! rollouts figure as a labelled point.

use super::{BenchOptions, run};
use crate::Error;
use crate::config::{LinkConfig, ModelKind, SystemKind};
use crate::eval::MakeEngine;
use crate::report::ReportError;
use plotters::prelude::*;
use serde::Serialize;
use std::path::Path;

/// Rollouts of each point of the links curve.
pub const LINK_ROLLOUTS: usize = 2000;
/// Links of the links curve.
pub const LINKS: [usize; 4] = [1, 2, 4, 8];
/// Demonstrations of the stored-samples curve.
pub const SAMPLE_DEMOS: [usize; 4] = [5, 20, 50, 200];
/// Rollouts of each point of the stored-samples curve.
pub const SAMPLE_ROLLOUTS: usize = 400;

/// One engine's curve: `(x, rollout-steps/s)` points.
#[derive(Clone, Debug, Serialize)]
pub struct Curve {
    pub backend: String,
    pub points: Vec<(f64, f64)>,
}

/// A rate measured outside this program, drawn as a point: `(rollouts, rollout-steps/s)`.
#[derive(Clone, Debug, Serialize)]
pub struct Reference {
    pub label: String,
    pub rollouts: f64,
    pub rate: f64,
}

/// Every measured curve.
#[derive(Clone, Debug, Serialize)]
pub struct Scaling {
    pub system: String,
    pub model: &'static str,
    pub controller: bool,
    pub threads: usize,
    pub rollouts: Vec<Curve>,
    pub links: Vec<Curve>,
    pub samples: Vec<Curve>,
    pub reference: Option<Reference>,
}

/// Measures the three sets on each `(label, engine)`; `progress` gets a line per run.
pub fn measure(
    opts: &BenchOptions,
    engines: &[(&str, MakeEngine)],
    reference: Option<Reference>,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<Scaling, Error> {
    let quiet = BenchOptions { split: false, ..opts.clone() };
    let rate = |o: &BenchOptions, label: &str, make: MakeEngine, x: &dyn Fn(&super::BenchRow) -> f64| {
        run(o, label, make, progress).map(|rows| rows.iter().map(|r| (x(r), r.rollout_steps_per_second)).collect())
    };
    let mut s = Scaling {
        system: opts.config.system_label(),
        model: opts.model.name(),
        controller: opts.controller,
        threads: rayon::current_num_threads(),
        rollouts: Vec::new(),
        links: Vec::new(),
        samples: Vec::new(),
        reference,
    };
    for &(label, make) in engines {
        let points = rate(&quiet, label, make, &|r| r.rollouts as f64)?;
        s.rollouts.push(Curve { backend: label.into(), points });
        let mut points = Vec::new();
        for links in LINKS {
            let mut o = BenchOptions { model: ModelKind::Analytic, rollouts: vec![LINK_ROLLOUTS], ..quiet.clone() };
            o.config.system.kind = SystemKind::Chain;
            o.config.system.links = Some(vec![LinkConfig { mass: 1.0, length: 1.0, damping: 0.0 }; links]);
            points.extend(rate(&o, label, make, &|_| links as f64)?);
        }
        s.links.push(Curve { backend: label.into(), points });
        let mut points = Vec::new();
        for demos in SAMPLE_DEMOS {
            // Always with the controller: open loop never queries the model.
            let mut o = BenchOptions {
                model: ModelKind::Weighted,
                rollouts: vec![SAMPLE_ROLLOUTS],
                controller: true,
                ..quiet.clone()
            };
            (o.config.system.kind, o.config.system.links) = (SystemKind::DoublePendulum, None);
            o.config.demos.n = demos;
            points.extend(rate(&o, label, make, &|r| r.model_samples as f64)?);
        }
        s.samples.push(Curve { backend: label.into(), points });
    }
    Ok(s)
}

fn fig_err<E: std::fmt::Display>(e: E) -> ReportError {
    ReportError::Figure(e.to_string())
}

const COLOURS: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189)];

/// One figure: rollout-steps/s against `x_label` on log–log axes, a line per curve.
fn figure(
    title: &str,
    x_label: &str,
    curves: &[Curve],
    reference: Option<&Reference>,
    legend: SeriesLabelPosition,
) -> Result<String, ReportError> {
    let all = curves.iter().flat_map(|c| c.points.iter().copied()).chain(reference.map(|r| (r.rollouts, r.rate)));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in all.filter(|(x, y)| *x > 0.0 && *y > 0.0) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (1.0, 10.0, 1.0, 10.0);
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d((x0 / 1.5..x1 * 1.5).log_scale(), (y0 / 2.0..y1 * 2.0).log_scale())
            .map_err(fig_err)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_desc("rollout-steps / s")
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(fig_err)?;
        for (i, c) in curves.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(c.points.iter().copied(), colour.stroke_width(2)))
                .map_err(fig_err)?
                .label(c.backend.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
            chart.draw_series(c.points.iter().map(|&p| Circle::new(p, 3, colour.filled()))).map_err(fig_err)?;
        }
        if let Some(r) = reference {
            chart
                .draw_series(std::iter::once(TriangleMarker::new((r.rollouts, r.rate), 6, BLACK.filled())))
                .map_err(fig_err)?
                .label(r.label.clone())
                .legend(|(x, y)| TriangleMarker::new((x + 9, y), 5, BLACK.filled()));
        }
        chart
            .configure_series_labels()
            .position(legend)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()
            .map_err(fig_err)?;
        root.present().map_err(fig_err)?;
    }
    Ok(svg)
}

impl Scaling {
    /// The three figures and `scaling.json`, as written to `dir`.
    pub fn files(&self) -> Result<Vec<(&'static str, String)>, ReportError> {
        let controller = if self.controller { "default controller" } else { "open loop" };
        let threads = self.threads;
        Ok(vec![
            (
                "rollouts.svg",
                figure(
                    &format!("{}, {}, {controller}, {threads} threads", self.system, self.model),
                    "rollouts",
                    &self.rollouts,
                    self.reference.as_ref(),
                    SeriesLabelPosition::LowerRight,
                )?,
            ),
            (
                "links.svg",
                figure(
                    &format!("chains of 1 kg, 1 m rods, analytic, {controller}, {LINK_ROLLOUTS} rollouts"),
                    "links",
                    &self.links,
                    None,
                    SeriesLabelPosition::LowerLeft,
                )?,
            ),
            (
                "samples.svg",
                figure(
                    &format!("double pendulum, weighted, default controller, {SAMPLE_ROLLOUTS} rollouts"),
                    "stored samples",
                    &self.samples,
                    None,
                    SeriesLabelPosition::LowerLeft,
                )?,
            ),
            ("scaling.json", serde_json::to_string_pretty(self).map_err(|e| ReportError::Json(e.to_string()))?),
        ])
    }

    /// Writes [`Self::files`] into `dir` (created if missing), all or nothing.
    pub fn write(&self, dir: &Path) -> Result<Vec<std::path::PathBuf>, ReportError> {
        Ok(crate::files::write_staged(dir, &self.files()?)?)
    }
}

/// The file names [`Scaling::write`] writes.
pub const FILES: [&str; 4] = ["rollouts.svg", "links.svg", "samples.svg", "scaling.json"];
