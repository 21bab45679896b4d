//! The `batch-eval` pipeline: config → system → demonstrations → ProMPs →
//! dynamics model → batched rollouts (online: absorb each batch) → metrics, and for learned
//! models the analytic baseline on the same seed and initial states.

use crate::Error;
use crate::config::{Backend, ModelKind, PrompConfig, ValidConfig};
use crate::control::{ControlSettings, LawKind, TimeTerms, clip};
use crate::demo::{DemoSpec, Demonstrations};
use crate::engine::transition::divergence_bounds;
use crate::engine::{BatchRequest, CpuEngine, Engine, EngineError, GpuEngine, LaneEngine, RolloutSetup, Trajectory};
use crate::metrics::{self, Moments, RunMetrics, StatSums, run_metrics};
use crate::model::gp::{GpError, GpInverseDynamics, SearchProgress, SearchWatch};
use crate::model::{AnalyticModel, GlobalModel, Model, ModelError, WeightedModel};
use crate::promp::{Basis, Promp, PrompError};
use crate::rng::Rng;
use crate::system::{Dynamics, System};
pub use crate::userdata::RunData;
pub use outcome::{CurvePoint, Evaluation, Run};

pub(crate) mod cache;
mod outcome;
use std::time::Instant;

/// Offline runs are executed in batches of at most this many rollouts, which bounds the
/// accumulators held open at once (the numbers do not depend on the split).
pub const OFFLINE_BATCH: usize = 4096;

/// Progress sink: told of the phases before the rollouts (the GP's hyperparameter search),
/// then called with the total number of rollouts to run, then per finished rollout. A sink can
/// also stop the run: [`Progress::cancelled`] is asked before every batch and, in the GP's
/// search, before every likelihood evaluation.
pub trait Progress: Sync {
    /// The rollouts start (and any phase before them has ended): `total` rollouts in all.
    fn start(&self, _total: u64) {}
    fn inc(&self, _n: u64) {}
    /// A phase before the rollouts, called as it advances: `name` has done `done` of `total`
    /// units of its work, which `detail` names first and then says more about, on one line
    /// (`{done}/{total} {detail}` reads as a sentence). The GP's search reports [`GP_SEARCH`],
    /// its finished L-BFGS starts, the likelihood evaluations and the best log marginal
    /// likelihood per joint so far.
    fn phase(&self, _name: &str, _done: u64, _total: u64, _detail: &str) {}
    /// Whether the caller asked the run to stop; the run then ends with [`Error::Cancelled`].
    fn cancelled(&self) -> bool {
        false
    }
    /// Most rollouts per offline batch, so that [`Progress::cancelled`] is asked often enough
    /// (`None`: [`OFFLINE_BATCH`]). The numbers do not depend on it (module `metrics`).
    fn max_batch(&self) -> Option<usize> {
        None
    }
}

/// No progress reporting.
pub struct Silent;
impl Progress for Silent {}

/// The name of the GP's hyperparameter search as a [`Progress::phase`].
pub const GP_SEARCH: &str = "GP hyperparameter search";

/// The GP's search reported as a phase of a [`Progress`], which can also stop it.
struct GpPhase<'a>(&'a dyn Progress);

impl SearchWatch for GpPhase<'_> {
    fn report(&self, p: &SearchProgress) {
        let best: Vec<String> = p.best_lml.iter().map(|b| b.map_or("-".into(), |v| format!("{v:.1}"))).collect();
        let detail =
            format!("L-BFGS starts done, {} LML evaluations, best LML per joint {}", p.evaluations, best.join(", "));
        self.0.phase(GP_SEARCH, p.starts_done, p.starts, &detail);
    }
    fn cancelled(&self) -> bool {
        self.0.cancelled()
    }
}

/// Learns the ProMP of the demonstrations' positions with `promp`'s basis (`basis` functions
/// of `width`, centres uniform on the demonstrations' time span, [`Basis::spanning`]), ridge
/// and observation noise; the one fit of `batch-eval`, `fit` and Python's `fit`.
pub fn fit_promp(demos: &Demonstrations, promp: &PrompConfig) -> Result<Promp, PrompError> {
    let basis = Basis::spanning(promp.basis, promp.width, &demos.times);
    Promp::fit(&demos.paths(Demonstrations::positions), &demos.times, basis, promp.ridge, promp.obs_noise)
}

/// Generates the configured demonstrations on the configured system.
pub fn generate_demos(config: &ValidConfig) -> Demonstrations {
    generate_demos_on(config, config.system(), config.demo_gains())
}

/// The configured demonstrations recorded on `system` (tracked with `gains`).
fn generate_demos_on(config: &ValidConfig, system: &System, gains: &crate::control::JointGains) -> Demonstrations {
    let times = config.time.times();
    let spec = DemoSpec {
        via_points: config.via_points(),
        via_noise: config.via_noise(),
        gains: gains.clone(),
        feedforward: system.tracking_feedforward(),
        torque_noise: crate::demo::effective_inertia(system).iter().map(|m| config.demos.torque_noise * m).collect(),
        times: &times,
        dt: config.time.dt,
        substeps: config.time.substeps,
    };
    Demonstrations::generate(system, &spec, config.demos.n, Rng::new(config.seed))
}

/// Builds the configured dynamics model from the demonstrations.
pub fn build_model(config: &ValidConfig, system: &System, demos: &Demonstrations) -> Result<Model, Error> {
    build_model_reporting(config, system, demos, &Silent)
}

/// [`build_model`], the GP's hyperparameter search reported to `progress` as the phase
/// [`GP_SEARCH`] and stopped by it ([`Error::Cancelled`]).
pub fn build_model_reporting(
    config: &ValidConfig,
    system: &System,
    demos: &Demonstrations,
    progress: &dyn Progress,
) -> Result<Model, Error> {
    let reg = config.model.regression(config.time.dt);
    let model = match config.model.kind {
        ModelKind::Analytic => Model::Analytic(AnalyticModel::new(system.clone())),
        ModelKind::Linear => Model::Global(GlobalModel::fit(system.dof(), &demos.samples(), &reg)?),
        ModelKind::Weighted => Model::Weighted(WeightedModel::fit(system.dof(), &demos.samples(), &reg)?),
        ModelKind::Gp => {
            let samples = demos.samples_lagged(config.model.gp.label.lag());
            let watch = GpPhase(progress);
            match GpInverseDynamics::fit_watched(system.dof(), &samples, &config.model.gp, config.seed, &watch) {
                Ok(gp) => Model::Gp(gp),
                Err(ModelError::Gp(GpError::Cancelled)) => return Err(Error::Cancelled),
                Err(e) => return Err(e.into()),
            }
        }
    };
    // `validate` allows a scale only for the forward models.
    Ok(if config.model.b_scale == 1.0 { model } else { Model::ScaledB(Box::new(model), config.model.b_scale) })
}

/// Creates the engine of one run from its per-time terms.
pub type MakeEngine<'a> = &'a dyn Fn(&TimeTerms<f64>) -> Result<Box<dyn Engine>, EngineError>;

/// The engines a run executes on.
#[derive(Clone, Copy)]
pub enum Engines<'a> {
    /// The engine of the config's `rollouts.backend` ([`configured_engine`]).
    Configured,
    /// Engines made by this function, one per run (model, baseline, reference).
    With(MakeEngine<'a>),
}

/// The engine of `rollouts.backend`: `cpu` the f64 lane engine, `cpu-scalar` the f64 scalar
/// engine (the same numbers), `gpu` the GPU engine (a typed
/// error without an adapter), `auto` the GPU engine on a hardware GPU (discrete or
/// integrated), else the CPU engine.
pub fn configured_engine(backend: Backend, terms: &TimeTerms<f64>) -> Result<Box<dyn Engine>, EngineError> {
    match backend {
        Backend::Cpu => Ok(Box::new(LaneEngine::new(terms))),
        Backend::CpuScalar => Ok(Box::new(CpuEngine::<f64>::new(terms))),
        Backend::Gpu => Ok(Box::new(GpuEngine::new(terms)?)),
        Backend::Auto => match crate::engine::gpu::context() {
            Ok(ctx) if ctx.is_hardware() => Ok(Box::new(GpuEngine::with_context(ctx, terms))),
            _ => Ok(Box::new(LaneEngine::new(terms))),
        },
    }
}

/// Everything a run needs before the first rollout but the model: the system,
/// demonstrations, the ProMP, its per-time terms and the controller settings.
pub struct Prepared {
    pub system: System,
    pub demos: Demonstrations,
    /// The demonstrations the model learns from when they are not `demos`: recorded on
    /// `model.learned_on`'s system.
    pub model_demos: Option<Demonstrations>,
    pub promp: Promp,
    pub terms: TimeTerms<f64>,
    /// Learned position marginals `μ_ki`, `σ_ki` (T × D).
    pub learned_mean: Vec<Vec<f64>>,
    pub learned_std: Vec<Vec<f64>>,
    /// Divergence bound per joint, `5·max_k σ_ki`.
    pub bounds: Vec<f64>,
    pub control: ControlSettings,
}

impl Prepared {
    /// Builds every piece of the pipeline of the module docs up to the rollouts, from the
    /// demonstrations and ProMP of `data` if given (checked against `config`'s system and
    /// grid), else generated and fitted. Reads no file: [`crate::tasks::prepare_run`] did.
    pub fn new(config: &ValidConfig, data: RunData) -> Result<Self, Error> {
        let system = config.system().clone();
        let demos = match data.demos {
            Some(d) => {
                crate::userdata::check_demos(config, d, config.demos.file.as_deref().unwrap_or("the demonstrations"))?
            }
            None => generate_demos(config),
        };
        demos.check_finite()?;
        let from_file = data.promp.is_some();
        let mut promp = match data.promp {
            Some(p) => crate::userdata::check_promp(
                config,
                p,
                config.promp.file.as_deref().unwrap_or("the ProMP"),
                &demos.times,
            )?,
            None => fit_promp(&demos, &config.promp)?,
        };
        // The run executes, and is measured against, the conditioned distribution.
        for v in &config.promp.via {
            promp = promp.condition(v.t, &v.q, v.std)?;
        }
        let times = &demos.times;
        let terms = TimeTerms::new(&promp, times.len(), config.time.dt).map_err(|e| match e {
            crate::promp::PrompError::SingularCovariance { step } if from_file => crate::userdata::singular_promp_file(
                config.promp.file.as_deref().unwrap_or("the ProMP"),
                step as f64 * config.time.dt,
                promp.obs_noise,
            ),
            e => e.into(),
        })?;
        let dof = system.dof();
        let (state_mean, state_std) = promp.state_marginals(times);
        let learned_mean: Vec<Vec<f64>> = state_mean.iter().map(|r| (0..dof).map(|i| r[2 * i]).collect()).collect();
        let learned_std: Vec<Vec<f64>> = state_std.iter().map(|r| (0..dof).map(|i| r[2 * i]).collect()).collect();
        let bounds = divergence_bounds(&learned_std);
        let model_demos = config.learned_on().map(|(other, gains)| generate_demos_on(config, other, gains));
        let control = control_settings(config, model_demos.as_ref().unwrap_or(&demos), &promp)?;
        Ok(Self { system, demos, model_demos, promp, terms, learned_mean, learned_std, bounds, control })
    }

    /// The demonstrations the model (and the clip limits) learn from.
    pub fn learning_demos(&self) -> &Demonstrations {
        self.model_demos.as_ref().unwrap_or(&self.demos)
    }

    /// The configured dynamics model, learned from [`Self::learning_demos`].
    pub fn model(&self, config: &ValidConfig) -> Result<Model, Error> {
        build_model(config, &self.system, self.learning_demos())
    }

    /// [`Self::model`], its learning reported to `progress` ([`build_model_reporting`]).
    pub fn model_reporting(&self, config: &ValidConfig, progress: &dyn Progress) -> Result<Model, Error> {
        build_model_reporting(config, &self.system, self.learning_demos(), progress)
    }

    /// The rollout setup shared by every batch of a run with `control`.
    pub fn setup<'a>(
        &'a self,
        config: &ValidConfig,
        control: &'a ControlSettings,
        measure_prediction: bool,
    ) -> RolloutSetup<'a> {
        RolloutSetup {
            system: &self.system,
            terms: &self.terms,
            control,
            rng: Rng::new(config.seed),
            substeps: config.time.substeps,
            bounds: &self.bounds,
            measure_prediction,
        }
    }
}

/// The controller settings of `config` for a run on `demos` (the ones the model learns from)
/// and the ProMP `promp`: the law, the PD backup's gains and reference, and the rate limits of
/// clipping (a second ProMP, on the same basis, of the demonstrations' motor signals, thesis
/// §3.1.4).
pub fn control_settings(config: &ValidConfig, demos: &Demonstrations, promp: &Promp) -> Result<ControlSettings, Error> {
    let clip = if config.control.clip {
        let motor = Promp::fit(
            &demos.paths(Demonstrations::controls),
            &demos.times,
            promp.basis.clone(),
            config.promp.ridge,
            0.0,
        )?;
        let limits = clip::rate_limits(&motor, &demos.times, config.control.clip_quantile);
        Some(limits.into_iter().map(|l| l * config.control.clip_scale).collect())
    } else {
        None
    };
    Ok(ControlSettings {
        law: config.control.law,
        pd: config.control.pd.then(|| config.pd_gains().clone()),
        pd_reference: config.control.pd_reference,
        pd_gain_mode: config.control.pd_gain_mode,
        clip_mode: config.control.clip_mode,
        clip,
        open_loop: None,
        feedforward: config.control.feedforward,
        push: config.control.push.as_ref().map(|p| crate::control::PushStep {
            step: (p.t / config.time.dt).round() as usize,
            torque: p.torque.clone(),
        }),
        excitation: (config.rollouts.online && config.rollouts.online_excitation > 0.0).then(|| {
            crate::demo::effective_inertia(config.system())
                .iter()
                .map(|m| config.rollouts.online_excitation * m)
                .collect()
        }),
    })
}

/// Executes `model` under `control` on the prepared run (`prep`, built from a config that
/// differs from `config` at most in its controller), then the analytic baseline and
/// reference on the same seed and initial states. The wall time counts from this call.
/// Offline the model is left as it was; online it absorbs every batch.
pub fn evaluate(
    config: &ValidConfig,
    prep: &Prepared,
    control: &ControlSettings,
    model: &mut Model,
    make: MakeEngine,
    progress: &dyn Progress,
) -> Result<Evaluation, Error> {
    let started = Instant::now();
    let learned = model.is_learned();
    let n = config.rollouts.n;
    let corrected = control.pd.is_some() || control.clip.is_some();
    let is_reference = !learned && !corrected && control.law == LawKind::Discrete;
    let push_rollouts = if control.push.is_some() { n.min(PUSH_ROLLOUTS) } else { 0 };
    // Under the discrete law the baseline (analytic, the run's law, no corrections) is the
    // reference's configuration: the same seed and initial states give the same run, so it
    // runs once and is reported under both names; unless a push needs the reference's first
    // rollouts, which the baseline records only for a learned model.
    let reference_is_baseline =
        (learned || corrected) && control.law == LawKind::Discrete && (learned || push_rollouts == 0);
    let runs = 1 + usize::from(learned || corrected) + usize::from(!is_reference && !reference_is_baseline);
    progress.start((runs * n) as u64);
    let grid = metrics::corr::CorrGrid::new(prep.terms.steps);
    let promp_corr = metrics::corr::promp_correlations(&prep.promp, &prep.demos.times, &grid);
    let target = Target { mu: &prep.learned_mean, sigma: &prep.learned_std, promp_corr: &promp_corr };
    // The push is measured against the same rollouts unpushed: every run below is unpushed.
    let pushed_control = control;
    let control = &ControlSettings { push: None, ..control.clone() };
    let plan = RunPlan {
        name: config.model.kind.name(),
        rollouts: n,
        batch: if config.rollouts.online { config.rollouts.online_batch } else { n.min(OFFLINE_BATCH) },
        online: config.rollouts.online,
        record: config.output.csv_rollouts.max(config.output.figure_rollouts).max(push_rollouts),
    };
    // The GP's local model is the kinematic one of A.6 and its signal an acceleration, so
    // the prediction errors of `ẏ ≈ B u + h` do not apply to it.
    let measure = learned && model.is_forward();
    let mut main = execute(&prep.setup(config, control, measure), make, model, &plan, &target, progress)?;

    // The analytic model on the same seed and initial states, offline, without PD or clipping:
    // under the run's own law (the thesis' baseline) and under the discrete law (the reference).
    let analytic_plan = RunPlan { name: "analytic", batch: n.min(OFFLINE_BATCH), online: false, ..plan };
    // Without PD and clipping their reference and mode do nothing: set to one value, so that
    // the analytic runs of two controllers that differ only there are one cache entry.
    // (Offline: no exploration either.)
    let analytic_settings = |law: LawKind, c: &ControlSettings| ControlSettings {
        law,
        pd: None,
        pd_reference: crate::control::PdReference::Shadow,
        pd_gain_mode: crate::control::PdGainMode::Fixed,
        clip: None,
        clip_mode: crate::control::ClipMode::Shadow,
        feedforward: true,
        excitation: None,
        ..c.clone()
    };
    // Cached per process (module `cache`) on the CPU engines only, whose construction is
    // cheap enough to ask for their backend's name (a GPU engine made by `Engines::With`
    // under a CPU config is asked, and then not cached: its variants share one name).
    let cached_backend = match config.rollouts.backend {
        Backend::Cpu | Backend::CpuScalar => Some(make(&prep.terms)?.backend()).filter(|b| b.starts_with("cpu")),
        Backend::Gpu | Backend::Auto => None,
    };
    let analytic_run = |law: LawKind, record: usize| -> Result<Run, Error> {
        let plain = analytic_settings(law, control);
        let key = cached_backend.as_ref().map(|backend| {
            let setup = prep.setup(config, &plain, false);
            cache::Key::of(&(
                backend,
                setup.system,
                &prep.promp,
                &prep.demos.times,
                &prep.bounds,
                setup.control,
                (config.seed, setup.substeps, n),
            ))
        });
        if let Some(run) = key.and_then(|k| cache::get(k, record)) {
            progress.inc(n as u64);
            return Ok(run);
        }
        let mut analytic = Model::Analytic(AnalyticModel::new(prep.system.clone()));
        // A cached run records as many rollouts as a baseline of this configuration would, so
        // that the reference of one run serves as the baseline of another (reproduce's arms).
        let kept = if key.is_some() { record.max(plan.record) } else { record };
        let plan = RunPlan { record: kept, ..analytic_plan };
        let mut run = execute(&prep.setup(config, &plain, false), make, &mut analytic, &plan, &target, progress)?;
        if let Some(k) = key {
            cache::put(k, &run);
        }
        run.trajectories.truncate(record);
        Ok(run)
    };
    let thesis_baseline = if learned || corrected {
        Some(analytic_run(control.law, if learned { plan.record } else { 0 })?)
    } else {
        None
    };
    let mut reference = match &thesis_baseline {
        Some(b) if reference_is_baseline => Some(Run {
            trajectories: b.trajectories.iter().take(push_rollouts).cloned().collect(),
            // Not run again: no time of its own (rollout_steps_per_second counts it once).
            wall_seconds: 0.0,
            ..b.clone()
        }),
        _ if is_reference => None,
        _ => Some(analytic_run(LawKind::Discrete, push_rollouts)?),
    };
    let (mut baseline, mut plain) = if learned { (thesis_baseline, None) } else { (None, thesis_baseline) };
    if let Some(push) = &pushed_control.push {
        // The same first rollouts pushed, offline (validate refuses a push online), for the
        // run and for the reference.
        let pushed_plan = RunPlan { rollouts: push_rollouts, batch: push_rollouts, record: push_rollouts, ..plan };
        let window = (PUSH_WINDOW / config.time.dt).round() as usize;
        let pushed = execute(&prep.setup(config, pushed_control, false), make, model, &pushed_plan, &target, progress)?;
        main.metrics.push_deflection =
            deflection(&pushed.trajectories, &main.trajectories, push.step, window, prep.system.dof());
        if let Some(r) = reference.as_mut() {
            let settings = analytic_settings(LawKind::Discrete, pushed_control);
            let mut analytic = Model::Analytic(AnalyticModel::new(prep.system.clone()));
            let plan = RunPlan { name: "analytic", ..pushed_plan };
            let pushed = execute(&prep.setup(config, &settings, false), make, &mut analytic, &plan, &target, progress)?;
            r.metrics.push_deflection =
                deflection(&pushed.trajectories, &r.trajectories, push.step, window, prep.system.dof());
        }
    }
    let replicates = config.verdict.null_replicates;
    let mut nulls: Vec<metrics::null::NullDistribution> = Vec::new();
    let spec = metrics::null::NullSpec {
        promp: &prep.promp,
        times: &prep.demos.times,
        mu: &prep.learned_mean,
        sigma: &prep.learned_std,
        promp_corr: &promp_corr,
    };
    let runs = [Some(&mut main), baseline.as_mut(), plain.as_mut(), reference.as_mut()];
    for run in runs.into_iter().flatten() {
        let kept = (run.metrics.rollouts - run.metrics.diverged) as usize;
        if kept < 2 {
            continue;
        }
        // One null per kept-rollout count (usually every run keeps them all).
        let null = match nulls.iter().position(|d| d.rollouts == kept) {
            Some(i) => &nulls[i],
            None => {
                nulls.push(metrics::null::NullDistribution::sample(&spec, kept, replicates, Rng::new(config.seed)));
                &nulls[nulls.len() - 1]
            }
        };
        run.metrics.attach_null(null, replicates);
    }
    Ok(Evaluation {
        config: config.config().clone(),
        times: prep.demos.times.clone(),
        dof: prep.system.dof(),
        clip_limits: control.clip.clone(),
        clamped_steps: prep.terms.clamped_steps,
        plan_rank: prep.terms.plan.rank,
        plan_dropped_variance: prep.terms.plan.dropped,
        most_negative_eig: prep.terms.most_negative_eig,
        learned_mean: prep.learned_mean.clone(),
        learned_std: prep.learned_std.clone(),
        main,
        baseline,
        plain,
        reference,
        wall_seconds: started.elapsed().as_secs_f64(),
        fit_seconds: 0.0,
    })
}

/// How one model is executed.
#[derive(Clone, Copy)]
struct RunPlan<'a> {
    name: &'a str,
    rollouts: usize,
    /// Rollouts per batch (online: per learning update).
    batch: usize,
    online: bool,
    /// Record trajectories of rollouts below this index.
    record: usize,
}

/// The learned position marginals the rollouts are compared with (T × D each), and the
/// ProMP's correlations on the run's [`metrics::corr::CorrGrid`].
struct Target<'a> {
    mu: &'a [Vec<f64>],
    sigma: &'a [Vec<f64>],
    promp_corr: &'a [f64],
}

/// Rollouts pushed to measure compliance (`control.push`): the first this many.
pub const PUSH_ROLLOUTS: usize = 200;

/// The window after a push over which its deflection peaks are taken, s: the immediate
/// response (a few periods of the stiffest loop), not the drift of a chain whose pushed
/// rollout never rejoins the unpushed one.
pub const PUSH_WINDOW: f64 = 0.25;

/// Mean over the rollouts kept in both of the peak |q_pushed − q| over the `window` steps
/// after step `step`, rad; `None` when no rollout was kept in both.
fn deflection(pushed: &[Trajectory], unpushed: &[Trajectory], step: usize, window: usize, dof: usize) -> Option<f64> {
    let n = 2 * dof;
    let peaks: Vec<f64> = pushed
        .iter()
        .zip(unpushed)
        .filter(|(p, u)| !p.diverged && !u.diverged && p.rollout == u.rollout)
        .map(|(p, u)| {
            let steps = (p.states.len() / n).min(step + 1 + window);
            (step + 1..steps)
                .flat_map(|k| (0..dof).map(move |i| (p.states[k * n + 2 * i] - u.states[k * n + 2 * i]).abs()))
                .fold(0.0, f64::max)
        })
        .collect();
    (!peaks.is_empty()).then(|| peaks.iter().sum::<f64>() / peaks.len() as f64)
}

/// Executes a plan in batches, absorbing each batch's samples into the model when online.
fn execute(
    setup: &RolloutSetup,
    make: MakeEngine,
    model: &mut Model,
    plan: &RunPlan,
    target: &Target,
    progress: &dyn Progress,
) -> Result<Run, Error> {
    let (n, batch, online, record) = (plan.rollouts, plan.batch, plan.online, plan.record);
    let started = Instant::now();
    let mut engine = make(setup.terms)?;
    let mut moments = Moments::new(setup.terms.steps, setup.system.dof());
    let mut trajectories = Vec::new();
    let mut curve = Vec::new();
    let tick = |k: u64| progress.inc(k);
    let batch = if online { batch } else { progress.max_batch().map_or(batch, |m| batch.min(m.max(1))) };
    let mut first = 0;
    while first < n {
        if progress.cancelled() {
            return Err(Error::Cancelled);
        }
        let count = batch.min(n - first);
        let req = BatchRequest { first, count, record_below: record, collect_samples: online };
        let out = engine.run_batch(setup, model, &req, &mut moments, &tick)?;
        if online {
            let mut sums = StatSums::default();
            let diverged = out.outcomes.iter().filter(|o| o.diverged).count();
            out.outcomes.iter().for_each(|o| sums.add(&o.stats));
            curve.push(CurvePoint {
                batch: curve.len(),
                rollouts_done: first + count,
                model_samples: model.sample_count(),
                metrics: RunMetrics::of_steps(&sums, count as u64, diverged as u64),
            });
            match model.absorb_watched(&out.samples, &GpPhase(progress)) {
                Err(ModelError::Gp(GpError::Cancelled)) => return Err(Error::Cancelled),
                r => r?,
            }
        }
        trajectories.extend(out.trajectories);
        first += count;
    }
    let metrics = run_metrics(&moments.finish(), target.mu, target.sigma, target.promp_corr);
    Ok(Run {
        model: plan.name.to_string(),
        metrics,
        trajectories,
        curve,
        wall_seconds: started.elapsed().as_secs_f64(),
        backend: engine.backend(),
        adapter: engine.adapter(),
    })
}
