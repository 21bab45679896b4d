//! `report.md`, `report.json` and the figures of a [`Reproduction`].

use super::{Arm, ArmResult, ArmStats, CurveStats, ExperimentResult, Match, Options, Reproduction, figures};
use crate::metrics::registry::{
    CLIPPED, CORR_ERROR, DIST_ERROR, DIST_ERROR_MAX, DIVERGED_FRACTION, P_VALUE, PD_SHARE, PRED_ERR_B, PRED_ERR_H,
    PRED_ERR_YDOT,
};
use crate::report::{ReportError, check_output_dir, write_staged};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The name of an experiment's figure in the output directory.
pub fn figure_name(id: &str) -> String {
    format!("{id}.svg")
}

impl Reproduction {
    /// Writes `report.md`, `report.json` and one SVG per experiment into `dir` (created if
    /// needed), all or nothing; returns the paths written.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
        check_output_dir(dir)?;
        let mut files = vec![("report.md".to_string(), self.markdown()), ("report.json".to_string(), self.json()?)];
        for e in &self.experiments {
            files.push((figure_name(e.experiment.id), figures::svg(e)?));
        }
        Ok(write_staged(dir, &files)?)
    }

    /// The command that reproduces this run.
    pub fn command(&self) -> String {
        let o = &self.options;
        if o.quick {
            format!(
                "promp-rollout reproduce --quick{}",
                if o.seeds != 1 { format!(" --seeds {}", o.seeds) } else { String::new() }
            )
        } else {
            format!("promp-rollout reproduce --seeds {}", o.seeds)
        }
    }

    /// `report.md`: a summary table, then one section per experiment.
    pub fn markdown(&self) -> String {
        let o = &self.options;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# Chapter 4 of \"Model Learning for Probabilistic Movement Primitives\" (Klink, 2016), reproduced\n"
        );
        let _ = writeln!(
            s,
            "`{}`: {} rollouts per run, {} (online experiments: {} demonstration sets, {}), CPU engine (f64), \
             {:.0} s wall ({:.0} s of runs, summed over the pairs wherever and whenever they ran).{}\n",
            self.command(),
            o.rollouts,
            seed_range(o.seeds),
            o.curve_sets,
            seed_range(o.curve_sets),
            self.wall_seconds,
            self.run_seconds,
            if o.quick {
                " **Quick run**: a smoke test at a reduced scale (the GP's hyperparameters searched on 50·d \
                 samples from one start, at most 500 samples); its numbers are not the chapter's."
            } else {
                ""
            }
        );
        s.push_str(&controllers());
        s.push_str(
            "\n## Summary\n\n| figure | experiment | thesis | matches: thesis' controller | why | matches: project's \
             controller | why |\n|---|---|---|---|---|---|---|\n",
        );
        for e in &self.experiments {
            let x = e.experiment;
            let _ = writeln!(
                s,
                "| {} | {} | {} | **{}** | {} | **{}** | {} |",
                x.id,
                x.title,
                x.thesis,
                e.matches.word(),
                e.why,
                e.matches_best.word(),
                e.why_best
            );
        }
        s.push_str(
            "\nPer variant, mean ± sd over the runs; `reproduces` and the thesis criterion count the runs that meet \
             them:\n\n",
        );
        header(&mut s, &["figure", "variant", "controller", "runs"], &SUMMARY);
        for e in &self.experiments {
            for v in &e.measured.variants {
                for a in v.arms() {
                    let _ = write!(
                        s,
                        "| {} | {} | {} | {} |",
                        e.experiment.id,
                        v.variant.label,
                        a.arm.name(),
                        a.runs.len()
                    );
                    cells(&mut s, a, &SUMMARY);
                }
            }
        }
        for e in &self.experiments {
            section(&mut s, e);
        }
        s
    }

    /// `report.json`: the options, and per experiment, variant and controller the statistics,
    /// the learning curve and every run's metrics and verdicts.
    pub fn json(&self) -> Result<String, ReportError> {
        let doc = JsonReport {
            command: self.command(),
            options: &self.options,
            wall_seconds: self.wall_seconds,
            run_seconds: self.run_seconds,
            experiments: self.experiments.iter().map(JsonExperiment::of).collect(),
        };
        serde_json::to_string_pretty(&doc).map_err(|e| ReportError::Json(e.to_string()))
    }
}

/// `seed 1` or `seeds 1–n`.
fn seed_range(n: u64) -> String {
    if n == 1 { "seed 1".into() } else { format!("seeds 1–{n}") }
}

/// The report's account of the two controllers and of the verdict (its bounds are the
/// embedded default's `[verdict]`).
fn controllers() -> String {
    let v = crate::config::Config::embedded().verdict;
    format!(
        "Every experiment runs under two controllers, on the same seeds, demonstrations and fitted models:\n\n\
- **thesis' controller**: the preset (`configs/<preset>.toml`) as it stands: the continuous-time law, the PD \
backup towards the conditioned mean path at a third of the tracking gains, the rate limit on the model-based \
signal: the reproduction proper.\n\
- **project's controller**: the `batch-eval` default's: the plan law (each rollout draws its own ProMP sample \
and the discrete-time law aims at it), the PD backup towards a shadow rollout at the tracking gains, the rate \
limit on the difference to the shadow's signal, the exploration torque of online runs; PD and clipping on or off \
as in the preset. \"Matches the thesis\" is judged for each, on `reproduces`: what the thesis' statements become \
with a better controller.\n\n\
Per run, `reproduces` (docs/verdict.md) means: the calibrated distribution test passes (p ≥ {p}: the share of \
500 sets of iid ProMP samples whose dist_error is at least the run's), under the plan law also the same test of \
`corr_error` (the mean |ρ_rollouts − ρ_ProMP| of each joint's position over 10 time pairs, which the thesis' \
law, Markov in the state, cannot pass: reported for it, not required), diverged ≤ {div}, a learned model's \
pred_err_B ≤ {b} and pred_err_h ≤ {h} (`model_accurate`: its errors against the simulated system's own), \
pd_share ≤ {pd} and clipped ≤ {clip} (a PD that tracks a sampled path is not the model reproducing). The \
`controls` rows are models that cannot control the robot: they must not reproduce. The thesis criterion means \
diverged ≤ 0.02 and dist_error ≤ baseline + 0.15, the baseline being the analytic model under the run's own law \
(the thesis' blue). Under the continuous law the baseline itself is far off at dt = 10 ms, so the thesis \
criterion is lenient there.\n",
        p = v.p_min,
        div = v.max_diverged,
        b = v.max_pred_err_b,
        h = v.max_pred_err_h,
        pd = v.max_pd_share,
        clip = v.max_clipped,
    )
}

fn section(s: &mut String, e: &ExperimentResult) {
    let x = e.experiment;
    let _ = writeln!(s, "\n## {}: {}\n", x.id, x.title);
    let _ = writeln!(s, "Thesis: {}.\n", x.thesis);
    let _ = writeln!(s, "Matches the thesis, thesis' controller: **{}**: {}.\n", e.matches.word(), e.why);
    let _ = writeln!(s, "Matches the thesis, project's controller: **{}**: {}.\n", e.matches_best.word(), e.why_best);
    header(s, &["variant", "preset", "controller", "runs"], &SECTION);
    for v in &e.measured.variants {
        for a in v.arms() {
            let _ = write!(s, "| {} | `{}` | {} | {} |", v.variant.label, v.variant.preset, a.arm.name(), a.runs.len());
            cells(s, a, &SECTION);
        }
    }
    let _ = writeln!(s, "\n![{}]({})", x.id, figure_name(x.id));
}

/// A column of report.md's tables over one controller's runs: its heading and its cell.
type Column = (&'static str, fn(&ArmResult) -> String);

/// The summary table's columns after the run's.
const SUMMARY: [Column; 10] = [
    ("dist_error", |a| a.stats.get(&DIST_ERROR).short()),
    ("p", |a| a.stats.get(&P_VALUE).short()),
    ("corr_error", |a| a.stats.get(&CORR_ERROR).short()),
    ("diverged", |a| a.stats.get(&DIVERGED_FRACTION).short()),
    ("reference", |a| a.stats.reference.short()),
    ("baseline", |a| a.stats.baseline.short()),
    ("pd_share", |a| a.stats.get(&PD_SHARE).short()),
    ("clipped", |a| a.stats.get(&CLIPPED).short()),
    ("reproduces", |a| format!("{}/{}", a.reproduces_count(), a.runs.len())),
    ("thesis criterion", |a| format!("{}/{}", a.thesis_count(), a.runs.len())),
];

/// An experiment's table's columns after the run's.
const SECTION: [Column; 9] = [
    ("dist_error", |a| a.stats.get(&DIST_ERROR).short()),
    ("dist_error max", |a| a.stats.get(&DIST_ERROR_MAX).short()),
    ("diverged", |a| a.stats.get(&DIVERGED_FRACTION).short()),
    ("pd_share", |a| a.stats.get(&PD_SHARE).short()),
    ("clipped", |a| a.stats.get(&CLIPPED).short()),
    ("pred_err ẏ / B / h", |a| {
        let errs = [&PRED_ERR_YDOT, &PRED_ERR_B, &PRED_ERR_H].map(|m| a.stats.get(m).short());
        errs.join(" / ")
    }),
    ("reproduces", |a| format!("{}/{}", a.reproduces_count(), a.runs.len())),
    ("thesis criterion", |a| format!("{}/{}", a.thesis_count(), a.runs.len())),
    ("wall s", |a| format!("{:.1}", a.stats.wall_seconds.mean)),
];

/// A table's heading row and separator: the `first` headings, then the columns'.
fn header(s: &mut String, first: &[&str], columns: &[Column]) {
    let headings: Vec<&str> = first.iter().copied().chain(columns.iter().map(|c| c.0)).collect();
    let _ = writeln!(s, "| {} |\n|{}", headings.join(" | "), "---|".repeat(headings.len()));
}

/// The rest of a row whose first cells are written: the columns' cells of `arm`.
fn cells(s: &mut String, arm: &ArmResult, columns: &[Column]) {
    for (_, cell) in columns {
        let _ = write!(s, " {} |", cell(arm));
    }
    s.push('\n');
}

#[derive(Serialize)]
struct JsonReport<'a> {
    command: String,
    options: &'a Options,
    /// The command's own wall time.
    wall_seconds: f64,
    /// The runs' seconds, summed.
    run_seconds: f64,
    experiments: Vec<JsonExperiment<'a>>,
}

#[derive(Serialize)]
struct JsonExperiment<'a> {
    id: &'static str,
    title: &'static str,
    thesis: &'static str,
    matches: Match,
    why: &'a str,
    matches_best: Match,
    why_best: &'a str,
    figure: String,
    wall_seconds: f64,
    variants: Vec<JsonVariant<'a>>,
}

impl<'a> JsonExperiment<'a> {
    fn of(e: &'a ExperimentResult) -> Self {
        Self {
            id: e.experiment.id,
            title: e.experiment.title,
            thesis: e.experiment.thesis,
            matches: e.matches,
            why: &e.why,
            matches_best: e.matches_best,
            why_best: &e.why_best,
            figure: figure_name(e.experiment.id),
            wall_seconds: e.wall_seconds,
            variants: e
                .measured
                .variants
                .iter()
                .map(|v| JsonVariant {
                    label: v.variant.label,
                    preset: v.variant.preset,
                    arms: v.arms().into_iter().map(JsonArm::of).collect(),
                })
                .collect(),
        }
    }
}

#[derive(Serialize)]
struct JsonVariant<'a> {
    label: &'static str,
    preset: &'static str,
    arms: Vec<JsonArm<'a>>,
}

#[derive(Serialize)]
struct JsonArm<'a> {
    arm: Arm,
    runs: usize,
    reproduces: usize,
    reproduces_thesis: usize,
    stats: &'a ArmStats,
    #[serde(skip_serializing_if = "curve_empty")]
    curve: &'a CurveStats,
    /// The first run's configuration (the others differ in the seed only).
    config: Option<&'a crate::config::Config>,
    seeds: Vec<JsonSeed<'a>>,
}

fn curve_empty(c: &&CurveStats) -> bool {
    c.points.is_empty()
}

impl<'a> JsonArm<'a> {
    fn of(a: &'a ArmResult) -> Self {
        Self {
            arm: a.arm,
            runs: a.runs.len(),
            reproduces: a.reproduces_count(),
            reproduces_thesis: a.thesis_count(),
            stats: &a.stats,
            curve: &a.curve,
            config: a.runs.first().map(|r| &r.evaluation.config),
            seeds: a
                .runs
                .iter()
                .map(|r| {
                    let ev = &r.evaluation;
                    let (v, t) = (ev.reproduces(), ev.reproduces_thesis());
                    JsonSeed {
                        seed: r.seed,
                        metrics: &ev.main.metrics,
                        baseline_dist_error: ev.baseline_metrics().dist_error,
                        reference_dist_error: ev.reference_metrics().dist_error,
                        reproduces: v.reproduces,
                        reproduces_reason: v.reason,
                        reproduces_thesis: t.reproduces,
                        reproduces_thesis_reason: t.reason,
                        wall_seconds: ev.wall_seconds,
                    }
                })
                .collect(),
        }
    }
}

#[derive(Serialize)]
struct JsonSeed<'a> {
    seed: u64,
    #[serde(flatten)]
    metrics: &'a crate::metrics::RunMetrics,
    baseline_dist_error: Option<f64>,
    reference_dist_error: Option<f64>,
    reproduces: bool,
    reproduces_reason: Option<String>,
    reproduces_thesis: bool,
    reproduces_thesis_reason: Option<String>,
    wall_seconds: f64,
}
