//! Output of `batch-eval`: the stdout table, `summary.json`, `rollouts.csv`, SVG figures
//! and, online, the learning curve (CSV + SVG).
//!
//! Files are written all or nothing, never over what is not a plain file ([`crate::files`]).

mod decimal;
pub mod figure;

use crate::engine::Trajectory;
use crate::eval::{Evaluation, Run};
use crate::metrics::RunMetrics;
use crate::metrics::registry::{CURVE, METRICS};
use rayon::prelude::*;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot write {path}: {reason}")]
    Write { path: String, reason: String },
    #[error("cannot draw figure: {0}")]
    Figure(String),
    #[error("cannot encode JSON: {0}")]
    Json(String),
    #[error(transparent)]
    File(#[from] crate::files::FileError),
}

/// `summary.json` and the `--json` object: the docs/math.md §9 metrics of the configured model at
/// top level, the analytic baseline beside them, and an echo of the configuration.
#[derive(Serialize)]
pub struct Summary<'a> {
    pub system: &'static str,
    pub model: &'a str,
    pub backend: &'a str,
    /// GPU adapter name; `null` on the CPU.
    pub adapter: Option<String>,
    pub seed: u64,
    pub demos: usize,
    /// Control steps of `time.dt` per rollout (300 by default), as `bench` counts them.
    pub steps: usize,
    /// Time points per rollout, t = 0 included: `steps + 1` (the rows of a rollout in
    /// `rollouts.csv`).
    pub time_points: usize,
    pub pd: bool,
    pub clip: bool,
    pub online: bool,
    #[serde(flatten)]
    pub metrics: &'a RunMetrics,
    /// The thesis' baseline: the analytic model under the run's law, same seed and initial
    /// states, no PD or clipping (the run's own metrics when it is that configuration).
    pub baseline: &'a RunMetrics,
    /// The reference: the analytic model, discrete law, no PD or clipping, same seed and
    /// initial states (the run's own metrics when it is that configuration).
    pub reference: &'a RunMetrics,
    /// docs/verdict.md: the calibrated test `p_value ≥ verdict.p_min` (under the plan law
    /// also `corr_p_value ≥ verdict.p_min`), `diverged_fraction ≤ verdict.max_diverged`,
    /// `model_accurate`, `pd_share ≤ verdict.max_pd_share`, `clipped ≤ verdict.max_clipped`.
    pub reproduces: bool,
    /// Why `reproduces` is false (`null` when it is true).
    pub reproduces_reason: Option<String>,
    /// A learned forward model's `pred_err_B ≤ verdict.max_pred_err_B` and `pred_err_h ≤
    /// verdict.max_pred_err_h` along the executed states (`null` where not measured: the
    /// analytic model, the GP).
    pub model_accurate: Option<bool>,
    pub model_accurate_reason: Option<String>,
    /// The same verdict for the exact-model reference (a run that fails where the reference
    /// also fails says more about the ProMP than about the model).
    pub reference_reproduces: bool,
    pub reference_reproduces_reason: Option<String>,
    /// `push_deflection` over the reference's (`control.push`; < 1: stiffer than the
    /// exact model without PD).
    pub push_ratio: Option<f64>,
    /// Why `push_ratio` is `null` although a push was set (`null` otherwise).
    pub push_ratio_reason: Option<String>,
    /// The thesis-era criterion: `diverged_fraction ≤ 0.02` and `dist_error ≤ baseline + 0.15`.
    pub reproduces_thesis: bool,
    /// Why `reproduces_thesis` is false (`null` when it is true).
    pub reproduces_thesis_reason: Option<String>,
    pub clip_limits: Option<&'a [f64]>,
    /// Steps whose Σ_s had negative eigenvalues clamped to 0, and the most negative one.
    pub sigma_s_clamped_steps: usize,
    /// The plan law's weight directions (at most 64) and the share of the weights' variance
    /// beyond them, which the plans leave out (3.7e-10 for the 200-demonstration quad
    /// pendulum, 0 for the other presets).
    pub plan_rank: usize,
    pub plan_dropped_variance: f64,
    pub sigma_s_most_negative_eig: f64,
    /// The whole run, s: `fit_seconds`, every run's rollouts and the null distributions.
    pub wall_seconds: f64,
    /// What came before the first rollout, s: demonstrations, ProMP fit, per-time terms and
    /// learning the model (the GP's hyperparameter search, tens of seconds, is most of it).
    pub fit_seconds: f64,
    /// Rollout-steps per second of rollouts alone (the fit and the nulls not counted).
    pub rollout_steps_per_second: f64,
    pub config: &'a crate::config::Config,
}

impl Evaluation {
    pub fn summary(&self) -> Summary<'_> {
        let (verdict, thesis, reference) = (self.reproduces(), self.reproduces_thesis(), self.reference_reproduces());
        let accurate = self.model_accurate();
        Summary {
            system: self.config.system.kind.name(),
            model: &self.main.model,
            backend: &self.main.backend,
            adapter: self.main.adapter.clone(),
            seed: self.config.seed,
            demos: self.config.demos.n,
            steps: self.times.len() - 1,
            time_points: self.times.len(),
            pd: self.config.control.pd,
            clip: self.config.control.clip,
            online: self.config.rollouts.online,
            metrics: &self.main.metrics,
            baseline: self.baseline_metrics(),
            reference: self.reference_metrics(),
            reproduces: verdict.reproduces,
            reproduces_reason: verdict.reason,
            model_accurate: accurate.as_ref().map(|v| v.reproduces),
            model_accurate_reason: accurate.and_then(|v| v.reason),
            reference_reproduces: reference.reproduces,
            reference_reproduces_reason: reference.reason,
            push_ratio: self.push_ratio(),
            push_ratio_reason: self.push_ratio_reason(),
            reproduces_thesis: thesis.reproduces,
            reproduces_thesis_reason: thesis.reason,
            clip_limits: self.clip_limits.as_deref(),
            sigma_s_clamped_steps: self.clamped_steps,
            plan_rank: self.plan_rank,
            plan_dropped_variance: self.plan_dropped_variance,
            sigma_s_most_negative_eig: self.most_negative_eig,
            wall_seconds: self.wall_seconds,
            fit_seconds: self.fit_seconds,
            rollout_steps_per_second: self.rollout_steps_per_second(),
            config: &self.config,
        }
    }

    pub fn summary_json(&self) -> Result<String, ReportError> {
        serde_json::to_string_pretty(&self.summary()).map_err(|e| ReportError::Json(e.to_string()))
    }

    /// The human-readable table printed on stdout.
    pub fn table(&self) -> String {
        let c = &self.config;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "promp-rollout batch-eval: {} | {} demos | {} rollouts x {} steps | model {}{}{}{} | {}",
            c.system_label(),
            c.demos.n,
            c.rollouts.n,
            self.times.len() - 1,
            self.main.model,
            if c.control.pd { " +pd" } else { "" },
            if c.control.clip { " +clip" } else { "" },
            if c.rollouts.online { format!(" online(batch {})", c.rollouts.online_batch) } else { String::new() },
            self.main.backend,
        );
        let labelled = [
            Some((self.main.model.clone(), &self.main)),
            self.baseline.as_ref().map(|r| (format!("{} (baseline)", r.model), r)),
            self.plain.as_ref().map(|r| (format!("{} (baseline)", r.model), r)),
            self.reference.as_ref().map(|r| (format!("{} (reference)", r.model), r)),
        ];
        let (labels, runs): (Vec<String>, Vec<&Run>) = labelled.into_iter().flatten().unzip();
        let _ = write!(s, "{:<20}", "metric");
        for label in &labels {
            let _ = write!(s, "{label:>22}");
        }
        s.push('\n');
        let f = |v: Option<f64>| v.map_or(OFF.to_string(), |x| format!("{x:.4}"));
        let row = |s: &mut String, label: &str, cell: &dyn Fn(&Run) -> String| {
            let _ = write!(s, "{label:<20}");
            for r in &runs {
                let _ = write!(s, "{:>22}", cell(r));
            }
            s.push('\n');
        };
        let is_reference = |r: &Run| self.reference.as_ref().is_some_and(|x| std::ptr::eq(r, x));
        // The correlation test is the plan law's: elsewhere its p is shown, not tested.
        let corr_untested = |r: &Run| {
            is_reference(r) || (std::ptr::eq(r, &self.main) && c.control.law != crate::control::LawKind::Plan)
        };
        for m in METRICS {
            row(&mut s, m.label, &|r| {
                // The baseline runs without PD and clipping; an action that is off has no share.
                let main = std::ptr::eq(r, &self.main);
                if !m.needs.on(main && c.control.pd, main && c.control.clip) {
                    OFF.into()
                } else if std::ptr::eq(m, &crate::metrics::registry::CORR_P_VALUE) && corr_untested(r) {
                    (m.get)(&r.metrics).map_or(OFF.to_string(), |x| format!("({x:.4})"))
                } else {
                    f((m.get)(&r.metrics))
                }
            });
            if let Some(null) = m.null {
                row(&mut s, "  null q95 / q99", &|r| {
                    let q = r.metrics.null.as_ref().and_then(null);
                    q.map_or(OFF.into(), |q| format!("{:.3} / {:.3}", q.q95, q.q99))
                });
            }
        }
        // Each run's rollouts alone; the fit before them and the total are on the last line.
        row(&mut s, "rollout_seconds", &|r| {
            // A reference that is the baseline's configuration reuses its rollouts.
            if is_reference(r) && r.wall_seconds == 0.0 {
                "(baseline's)".into()
            } else {
                format!("{:.3}", r.wall_seconds)
            }
        });
        let say = |v: &crate::metrics::Verdict| match &v.reason {
            None => "yes".to_string(),
            Some(why) => format!("no ({why})"),
        };
        let v = &c.verdict;
        let corr = if c.control.law == crate::control::LawKind::Plan {
            format!(", corr p >= {}", v.p_min)
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "reproduces (p >= {}{corr}, diverged <= {}, pred_err_B <= {}, pred_err_h <= {}, pd_share <= {}, clipped <= {}): {}",
            v.p_min,
            v.max_diverged,
            v.max_pred_err_b,
            v.max_pred_err_h,
            v.max_pd_share,
            v.max_clipped,
            say(&self.reproduces())
        );
        if self.reference.is_some() {
            let _ = writeln!(
                s,
                "  the exact-model reference (discrete law: no corr test), same bounds: {}",
                say(&self.reference_reproduces())
            );
        }
        if let Some(push) = &c.control.push {
            let torque: Vec<String> = push.torque.iter().map(|t| format!("{t}")).collect();
            let _ = writeln!(
                s,
                "push: every metric above but push_deflection is of the unpushed rollouts; push_deflection is of the first {} rollouts, again, pushed by [{}] N·m over the step at t = {} s",
                c.rollouts.n.min(crate::eval::PUSH_ROLLOUTS),
                torque.join(", "),
                push.t
            );
        }
        if let Some(r) = self.push_ratio() {
            let _ =
                writeln!(s, "push_deflection / reference's: {r:.3} (below 1: stiffer than the exact model without PD)");
        } else if let Some(why) = self.push_ratio_reason() {
            let _ = writeln!(s, "push_deflection / reference's: not measured: {why}");
        }
        let _ = writeln!(
            s,
            "reproduces_thesis (diverged <= {}, dist_error <= baseline + {}): {}",
            crate::metrics::REPRODUCE_MAX_DIVERGED,
            crate::metrics::THESIS_MARGIN,
            say(&self.reproduces_thesis())
        );
        let _ = writeln!(
            s,
            "reading it: a p_value is the share of the null's replicates (samples of the learned distribution itself) at least as far from it as the rollouts; high is good, below {} fails; it is not a share of good rollouts. In parentheses: a corr p_value the verdict does not test (only the plan law reproduces the correlation across time)",
            v.p_min
        );
        let _ = writeln!(
            s,
            "total {:.3} s (fit {:.3} s: demonstrations, ProMP, model), {:.0} rollout-steps/s",
            self.wall_seconds,
            self.fit_seconds,
            self.rollout_steps_per_second()
        );
        s
    }

    /// `rollouts.csv`: `model,rollout,t,q1,dq1,…,u1,…,uD,diverged` for the recorded rollouts
    /// (u empty on the last step; NaN after a divergence).
    pub fn rollouts_csv(&self) -> String {
        let d = self.dof;
        let mut s = format!("model,rollout,t{}", crate::system::state_columns(d));
        for i in 1..=d {
            let _ = write!(s, ",u{i}");
        }
        s.push_str(",diverged\n");
        let limit = self.config.output.csv_rollouts;
        // Formatting the floats is most of the file's cost: one string per trajectory, made
        // in parallel and joined in order (the same bytes as one pass), a chunk at a time so
        // that the parts never hold more than a chunk's share of the file beside it.
        let rows: Vec<(&str, &Trajectory)> = std::iter::once(&self.main)
            .chain(self.baseline.as_ref())
            .flat_map(|run| run.trajectories.iter().filter(|t| t.rollout < limit).map(|t| (run.model.as_str(), t)))
            .collect();
        for chunk in rows.chunks(256) {
            let parts: Vec<String> = chunk.par_iter().map(|&(model, tr)| self.trajectory_csv(model, tr)).collect();
            s.reserve(parts.iter().map(String::len).sum());
            parts.iter().for_each(|p| s.push_str(p));
        }
        s
    }

    /// The `rollouts.csv` rows of one trajectory of `model`.
    fn trajectory_csv(&self, model: &str, tr: &Trajectory) -> String {
        let d = self.dof;
        let mut s = String::new();
        for (k, t) in self.times.iter().enumerate() {
            let _ = write!(s, "{model},{},", tr.rollout);
            decimal::push_f64(&mut s, *t);
            for v in &tr.states[k * 2 * d..(k + 1) * 2 * d] {
                s.push(',');
                decimal::push_f64(&mut s, *v);
            }
            for j in 0..d {
                s.push(',');
                if let Some(v) = tr.controls.get(k * d + j) {
                    decimal::push_f64(&mut s, *v);
                }
            }
            let _ = writeln!(s, ",{}", tr.diverged as u8);
        }
        s
    }

    /// `learning_curve.csv` (online runs): `batch,rollouts_done,model_samples` and the
    /// metrics of [`CURVE`] (empty where a batch has no value).
    pub fn curve_csv(&self) -> String {
        let mut s = String::from("batch,rollouts_done,model_samples");
        CURVE.iter().for_each(|m| {
            s.push(',');
            s.push_str(m.name);
        });
        s.push('\n');
        for p in &self.main.curve {
            let _ = write!(s, "{},{},{}", p.batch, p.rollouts_done, p.model_samples);
            for m in CURVE {
                let _ = write!(s, ",{}", (m.get)(&p.metrics).map_or(String::new(), |x| x.to_string()));
            }
            s.push('\n');
        }
        s
    }

    /// Writes every output file into `dir` (created if needed); returns the paths written.
    ///
    /// All or nothing: every file is rendered and written under a `.tmp` name first; only
    /// when all of them are written are they renamed into place. An offline run removes the
    /// `learning_curve.*` files an earlier online run left in `dir`.
    pub fn write_outputs(&self, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
        let online = !self.main.curve.is_empty();
        check_output_dir(dir)?;
        let mut files = vec![
            ("summary.json", self.summary_json()?),
            ("rollouts.csv", self.rollouts_csv()),
            ("distribution.svg", figure::distribution_svg(self)?),
        ];
        if online {
            files.push(("learning_curve.csv", self.curve_csv()));
            files.push(("learning_curve.svg", figure::learning_curve_svg(&self.main.curve)?));
        }
        let written = write_staged(dir, &files)?;
        if !online {
            for name in CURVE_FILES {
                let stale = dir.join(name);
                if stale.is_file() {
                    std::fs::remove_file(&stale).map_err(|e| ReportError::Write {
                        path: stale.display().to_string(),
                        reason: format!("cannot remove the stale file of an earlier online run: {e}"),
                    })?;
                }
            }
        }
        Ok(written)
    }
}

/// What the table prints where a value does not apply: a metric whose action is off
/// (`pd_share`, `clipped`), or one the run has none of (`pred_err_B` of the analytic model).
/// One sign for both (ASCII, so that a terminal without the font and `grep` agree).
pub const OFF: &str = "-";

/// The files of every `batch-eval` run.
pub const OUTPUT_FILES: [&str; 3] = ["summary.json", "rollouts.csv", "distribution.svg"];
/// The files of an online run.
pub const CURVE_FILES: [&str; 2] = ["learning_curve.csv", "learning_curve.svg"];

pub use crate::files::{check_output_file, write_atomic, write_staged};

/// Checks, before a run starts, that `batch-eval` can write its files into `dir`
/// ([`crate::files::check_output_dir`] with every output name, the learning curve's included).
pub fn check_output_dir(dir: &Path) -> Result<(), ReportError> {
    let names: Vec<&str> = OUTPUT_FILES.iter().chain(CURVE_FILES.iter()).copied().collect();
    Ok(crate::files::check_output_dir(dir, &names)?)
}
