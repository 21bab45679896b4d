//! What a run produced: each model's [`Run`], the whole [`Evaluation`] with its baseline
//! and reference, and the verdicts read off them.

use crate::config::Config;
use crate::control::LawKind;
use crate::engine::Trajectory;
use crate::metrics::{self, RunMetrics};
use serde::Serialize;

/// One point of an online learning curve: the metrics of one batch of rollouts alone
/// ([`RunMetrics::of_steps`]: those of [`metrics::registry::CURVE`]), which it reads as
/// (`point.pd_share`).
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct CurvePoint {
    /// Batch index, from 0.
    pub batch: usize,
    /// Rollouts executed once this batch finished.
    pub rollouts_done: usize,
    /// Samples in the model while this batch ran.
    pub model_samples: usize,
    #[serde(flatten)]
    pub metrics: RunMetrics,
}

/// The result of executing one model.
#[derive(Clone)]
pub struct Run {
    /// "weighted", "linear", "analytic".
    pub model: String,
    pub metrics: RunMetrics,
    /// Recorded rollouts (the first `output.csv_rollouts` / `figure_rollouts`).
    pub trajectories: Vec<Trajectory>,
    /// Online learning curve (empty offline).
    pub curve: Vec<CurvePoint>,
    pub wall_seconds: f64,
    pub backend: String,
    /// GPU adapter name; `None` on the CPU.
    pub adapter: Option<String>,
}

/// Everything `batch-eval` produced.
pub struct Evaluation {
    pub config: Config,
    pub times: Vec<f64>,
    pub dof: usize,
    /// Learned position marginals `μ_ki`, `σ_ki` (T × D).
    pub learned_mean: Vec<Vec<f64>>,
    pub learned_std: Vec<Vec<f64>>,
    /// The configured model's run.
    pub main: Run,
    /// The thesis' baseline (blue) for learned models: the analytic model under the run's law,
    /// without PD or clipping, same seed and initial states; drawn in the figure and written
    /// to `rollouts.csv`.
    pub baseline: Option<Run>,
    /// For the analytic model with PD or clipping: the same without them (metrics only), the
    /// thesis-era yardstick of such a run.
    pub plain: Option<Run>,
    /// The reference (docs/math.md §9): the analytic model, discrete law, no PD, no clipping, same
    /// seed and initial states (metrics only); `None` when the run is that configuration.
    pub reference: Option<Run>,
    /// Rate limits per joint when clipping is on.
    pub clip_limits: Option<Vec<f64>>,
    pub clamped_steps: usize,
    /// The plan law's weight directions r and the share of `tr Σ_w` beyond them
    /// ([`crate::control::PlanTerms`]).
    pub plan_rank: usize,
    pub plan_dropped_variance: f64,
    pub most_negative_eig: f64,
    /// The whole run, s: what came before the rollouts ([`Self::fit_seconds`]), every run's
    /// rollouts and the null distributions.
    pub wall_seconds: f64,
    /// What came before the first rollout, s: the demonstrations, the ProMP fit, the per-time
    /// terms and learning the model (the GP's hyperparameter search); 0 for [`evaluate`](super::evaluate)
    /// alone, which starts at the rollouts, and for `reproduce`'s second arm where it runs
    /// the model learned for the first.
    pub fit_seconds: f64,
}

impl Evaluation {
    /// The thesis-era yardstick's metrics: the baseline's, the plain analytic run's, or the
    /// run's own when it is the analytic model without corrective actions.
    pub fn baseline_metrics(&self) -> &RunMetrics {
        self.baseline.as_ref().or(self.plain.as_ref()).map_or(&self.main.metrics, |r| &r.metrics)
    }

    /// The reference's metrics (the run's own when it is the reference configuration).
    pub fn reference_metrics(&self) -> &RunMetrics {
        self.reference.as_ref().map_or(&self.main.metrics, |r| &r.metrics)
    }

    /// `reproduces` (docs/verdict.md): the calibrated distribution test (and under the plan
    /// law the correlation test), divergence, the model's accuracy and the correction
    /// effort, with the thresholds of `[verdict]`.
    pub fn reproduces(&self) -> metrics::Verdict {
        metrics::verdict(&self.main.metrics, &self.config.verdict, self.config.control.law == LawKind::Plan)
    }

    /// `model_accurate` (docs/verdict.md): the learned model's prediction errors of `B` and
    /// `h` along the executed states within `[verdict]`'s bounds; `None` where they are not
    /// measured (the analytic model, the GP).
    pub fn model_accurate(&self) -> Option<metrics::Verdict> {
        metrics::model_accurate(&self.main.metrics, &self.config.verdict)
    }

    /// The same verdict for the exact-model reference (the discrete law: the correlation
    /// test is not required of it).
    pub fn reference_reproduces(&self) -> metrics::Verdict {
        metrics::verdict(self.reference_metrics(), &self.config.verdict, false)
    }

    /// `reproduces_thesis` (the thesis-era criterion, docs/verdict.md): against the baseline,
    /// `dist_error ≤ baseline + 0.15`.
    pub fn reproduces_thesis(&self) -> metrics::Verdict {
        metrics::thesis_verdict(&self.main.metrics, self.baseline_metrics(), metrics::THESIS_MARGIN, "baseline")
    }

    /// `push_deflection` of the run over the exact-model reference's (`control.push`).
    pub fn push_ratio(&self) -> Option<f64> {
        let (run, reference) = (self.main.metrics.push_deflection?, self.reference_metrics().push_deflection?);
        (reference > 0.0).then(|| run / reference)
    }

    /// Why [`Evaluation::push_ratio`] is `None` although a push was set (`None` otherwise). A
    /// deflection is measured over the pushed rollouts that did not diverge: a push that
    /// throws every one out of the divergence band leaves nothing to measure.
    pub fn push_ratio_reason(&self) -> Option<String> {
        self.config.control.push.as_ref()?;
        if self.push_ratio().is_some() {
            return None;
        }
        let of = |what: &str| {
            format!(
                "every pushed rollout of {what} left the divergence band (5 max σ of the ProMP, docs/math.md §9): \
                 a smaller push measures it"
            )
        };
        Some(match (self.main.metrics.push_deflection, self.reference_metrics().push_deflection) {
            (None, _) => of("the run"),
            (_, None) => of("the exact-model reference (no feedback)"),
            _ => "the reference did not move under the push".into(),
        })
    }

    /// Rollout-steps (one control step with its substeps) per second over all runs.
    pub fn rollout_steps_per_second(&self) -> f64 {
        let steps = (self.times.len() - 1) as f64;
        let runs = [Some(&self.main), self.baseline.as_ref(), self.plain.as_ref(), self.reference.as_ref()];
        // A run reported under two names (the reference that is the baseline) has no time of
        // its own and counts once.
        let runs = runs.into_iter().flatten().filter(|r| r.wall_seconds > 0.0);
        let (work, secs) =
            runs.fold((0.0, 0.0), |(w, s), r| (w + r.metrics.rollouts as f64 * steps, s + r.wall_seconds));
        if secs > 0.0 { work / secs } else { 0.0 }
    }
}
