//! `promp-rollout reproduce`: every experiment of the thesis' chapter 4 (figures 4.1–4.10)
//! and figure 5.1, over seeds, under two controllers, with a report of what matches the
//! thesis.
//!
//! Each variant of an experiment is a preset of `configs/` ([`experiments::PRESETS`]) run
//! per seed under two [`Arm`]s: the thesis' own controller (the preset as it stands) and the
//! project's best (the embedded default's law, PD reference, gains and clipping mode, with
//! the preset's PD and clipping switches). Both arms of a seed share the demonstrations, the
//! ProMP and the fitted model (only the controller differs), so each model is fitted once.
//! A run that several experiments use (figure 4.9's weighted LR is figure 4.5's PD + clip) is
//! run once. "Matches the thesis" is judged for each arm: the thesis' arm is the
//! reproduction, the best arm shows what the thesis' statements become with a better
//! controller.

pub mod checkpoint;
pub mod experiments;
mod figures;
mod report;
mod runner;
mod stats;

use runner::Runner;

pub use checkpoint::{Checkpoints, PairRow, SavedEvaluation};
pub use experiments::{EXPERIMENTS, Experiment, FigureKind, Runs, Variant};
pub use stats::{ArmStats, CurveStat, CurveStats, Stat};

use crate::Error;
use crate::config::{Backend, Config, ConfigError, ModelKind, Setting, ValidConfig};
use crate::eval::{Evaluation, Progress, Silent};
use serde::Serialize;
use std::rc::Rc;

/// Most seeds (and demonstration sets) per experiment. The full chapter took 2362 s at 5
/// seeds on 2 cores (docs/chapter4/report.md), so this count is some 5 days there: beyond it
/// a request is a typo, not a plan.
pub const MAX_SEEDS: u64 = 1000;

/// How much to run.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct Options {
    /// Seeds 1..=seeds per experiment (the thesis' figures are single runs; 5 gives mean ± sd).
    pub seeds: u64,
    /// Demonstration sets (seeds 1..=curve_sets) of the online experiments (thesis: 10).
    pub curve_sets: u64,
    /// Rollouts per run (thesis: 200).
    pub rollouts: usize,
    /// The smoke-test scale: fewer rollouts, sets and a cheaper GP hyperparameter search.
    pub quick: bool,
    /// `--set KEY=VALUE`s applied to every preset before the arms (e.g. `demos.torque_noise=0`).
    pub set: Vec<String>,
    /// Run only these experiments (ids such as `fig4.9`); empty: all of them.
    pub only: Vec<String>,
}

impl Options {
    /// The thesis' scale: 200 rollouts, `seeds` seeds, 10 demonstration sets (or `seeds`, if more).
    pub fn full(seeds: u64) -> Self {
        Self { seeds, curve_sets: seeds.max(10), rollouts: 200, quick: false, set: Vec::new(), only: Vec::new() }
    }

    /// The CI smoke run: 1 seed, 2 demonstration sets, 100 rollouts, and the GP's
    /// hyperparameters searched on 50·d samples from one start, conditioned on at most 500.
    pub fn quick() -> Self {
        Self { seeds: 1, curve_sets: 2, rollouts: 100, quick: true, set: Vec::new(), only: Vec::new() }
    }

    /// The scale of `reproduce [--quick] [--seeds N]`: [`Options::quick`] or the full chapter
    /// at 5 seeds, then `seeds` seeds (and at least as many demonstration sets).
    pub fn scaled(quick: bool, seeds: Option<u64>) -> Result<Self, Error> {
        let mut options = if quick { Self::quick() } else { Self::full(5) };
        if let Some(n) = seeds {
            if n == 0 {
                return Err(crate::tasks::usage("--seeds", "must be at least 1"));
            }
            options.seeds = n;
            options.curve_sets = options.curve_sets.max(n);
        }
        Ok(options)
    }

    /// The seeds an experiment runs.
    pub fn seeds_of(&self, runs: Runs) -> std::ops::RangeInclusive<u64> {
        1..=match runs {
            Runs::Seeds => self.seeds,
            Runs::DemoSets => self.curve_sets,
        }
    }

    /// Refuses an unknown `--only` id, more than [`MAX_SEEDS`] seeds, or a `--set` that no
    /// preset takes, before any work.
    pub fn check(&self) -> Result<(), Error> {
        if let Some(bad) = self.only.iter().find(|id| !EXPERIMENTS.iter().any(|e| e.id == id.as_str())) {
            let ids: Vec<&str> = EXPERIMENTS.iter().map(|e| e.id).collect();
            return Err(Error::Config(ConfigError::Invalid {
                key: "--only",
                reason: format!("no experiment {bad:?} (one of {})", ids.join(", ")),
            }));
        }
        if self.seeds > MAX_SEEDS || self.curve_sets > MAX_SEEDS {
            return Err(Error::Config(ConfigError::Invalid {
                key: "--seeds",
                reason: format!("at most {MAX_SEEDS} (each seed is one run per preset, seconds to minutes each)"),
            }));
        }
        Runner::presets(self).map(|_| ())
    }

    /// The preset with this scale applied: seed, rollouts, no CSV, the CPU engine.
    fn apply(&self, preset: &Config, seed: u64) -> Config {
        let mut c = preset.clone();
        c.seed = seed;
        c.rollouts.n = self.rollouts;
        c.rollouts.backend = Backend::Cpu;
        c.output.csv_rollouts = 0;
        if self.quick && c.model.kind == ModelKind::Gp {
            c.model.gp.subset_per_dim = 50;
            c.model.gp.max_samples = 500;
            c.model.gp.restarts = 0;
            c.model.gp.max_iters = 50;
        }
        c
    }
}

/// The controller a run executes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Arm {
    /// The preset as it stands: the continuous-time law, PD towards the conditioned mean path
    /// at a third of the tracking gains, the rate limit on the signal.
    Thesis,
    /// The embedded default's controller: the plan law, the shadow PD reference at the
    /// tracking gains, the rate limit on the difference to the shadow's signal, the
    /// exploration of online runs.
    Best,
}

impl Arm {
    pub const BOTH: [Arm; 2] = [Arm::Thesis, Arm::Best];

    pub fn name(self) -> &'static str {
        match self {
            Arm::Thesis => "thesis' controller",
            Arm::Best => "project's controller",
        }
    }

    /// The controller keys the project's arm takes from the embedded default (with the
    /// exploration of online runs, which the plan law needs); the PD and clipping switches
    /// stay the preset's.
    pub const BEST_KEYS: [&'static str; 7] = [
        "control.law",
        "control.pd_reference",
        "control.pd_gain_scale",
        "control.clip_mode",
        "control.clip_scale",
        "control.clip_quantile",
        "rollouts.online_excitation",
    ];

    /// This arm as settings over a preset: none for the thesis' arm, [`Self::BEST_KEYS`] at
    /// their embedded-default values for the project's.
    pub fn settings(self) -> Vec<Setting> {
        if self == Arm::Thesis {
            return Vec::new();
        }
        // Invariant: the embedded default serialises, and each key names one of its values
        // (`tests::the_best_arm_changes_the_controller_only`).
        let default = toml::Value::try_from(Config::embedded()).expect("the default config serialises");
        Self::BEST_KEYS
            .iter()
            .map(|key| {
                let value = key.split('.').try_fold(&default, |v, part| v.get(part)).expect("a key of the default");
                Setting { key: key.to_string(), value: value.clone() }
            })
            .collect()
    }

    /// `config` with this arm's settings, validated.
    pub fn config(self, config: &Config) -> Result<ValidConfig, Error> {
        let mut c = config.clone();
        c.set(&self.settings())?;
        Ok(c.validate()?)
    }
}

/// "Matches the thesis": all, some or none of the thesis' statements hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Match {
    Yes,
    Partly,
    No,
}

impl Match {
    pub fn word(self) -> &'static str {
        match self {
            Match::Yes => "yes",
            Match::Partly => "partly",
            Match::No => "no",
        }
    }
}

/// One run: a preset under one arm on one seed.
pub struct SeedRun {
    pub seed: u64,
    pub evaluation: Evaluation,
}

/// The runs of one variant under one arm, and their statistics.
pub struct ArmResult {
    pub arm: Arm,
    pub runs: Vec<Rc<SeedRun>>,
    pub stats: ArmStats,
    /// Online runs: the learning curve's mean ± sd over the runs, batch by batch.
    pub curve: CurveStats,
}

impl ArmResult {
    fn new(arm: Arm, runs: Vec<Rc<SeedRun>>) -> Self {
        let evs: Vec<&Evaluation> = runs.iter().map(|r| &r.evaluation).collect();
        Self { arm, stats: ArmStats::of(&evs), curve: CurveStats::of(&evs), runs }
    }

    /// Runs that meet `reproduces` (against the exact-model reference).
    pub fn reproduces_count(&self) -> usize {
        self.runs.iter().filter(|r| r.evaluation.reproduces().reproduces).count()
    }

    /// Runs that meet `reproduces_thesis` (the thesis-era criterion, against the baseline).
    pub fn thesis_count(&self) -> usize {
        self.runs.iter().filter(|r| r.evaluation.reproduces_thesis().reproduces).count()
    }

    /// The share of runs that meet `reproduces`: what "matches the thesis" is judged on.
    pub fn rate(&self) -> f64 {
        self.reproduces_count() as f64 / self.runs.len().max(1) as f64
    }

    /// `k/n reproduce (thesis criterion k'/n)`.
    pub fn counts(&self) -> String {
        let n = self.runs.len();
        format!("{}/{n} reproduce (thesis criterion {}/{n})", self.reproduces_count(), self.thesis_count())
    }

    /// `dist_error` as mean ± sd.
    pub fn dist(&self) -> String {
        self.stats.metrics.get(&crate::metrics::registry::DIST_ERROR).short()
    }
}

/// One variant under both arms.
pub struct VariantResult {
    pub variant: Variant,
    pub thesis: ArmResult,
    pub best: ArmResult,
}

impl VariantResult {
    pub fn arms(&self) -> [&ArmResult; 2] {
        [&self.thesis, &self.best]
    }
}

/// What an experiment measured, variant by variant.
pub struct Measured {
    pub variants: Vec<VariantResult>,
}

/// One experiment's outcome.
pub struct ExperimentResult {
    pub experiment: &'static Experiment,
    pub measured: Measured,
    /// Whether the thesis' controller's measurement matches the thesis.
    pub matches: Match,
    /// One line on why, with the numbers.
    pub why: String,
    /// The same for the project's controller.
    pub matches_best: Match,
    pub why_best: String,
    /// Wall seconds of the runs first made for this experiment.
    pub wall_seconds: f64,
}

/// The whole chapter.
pub struct Reproduction {
    pub options: Options,
    pub experiments: Vec<ExperimentResult>,
    /// Wall seconds of the command that made the report (a caller that ran pairs elsewhere
    /// first, Python's Ray and executor backends, adds its own time).
    pub wall_seconds: f64,
    /// Seconds the runs took, summed wherever and whenever they ran (a pair restored from a
    /// checkpoint counts the seconds it took when it was run): more than the wall time when
    /// runs ran side by side.
    pub run_seconds: f64,
}

/// Which runs of the chapter a call makes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// Every run that the checkpoints do not hold, then the report.
    All,
    /// Only the (preset, seed) pairs of this shard (in the order experiments first use
    /// them), into the checkpoints; no report.
    Shard(crate::sweep::Shard),
    /// None: the report of the pairs the checkpoints hold (`--collect`); a missing pair is
    /// an error.
    Collected,
}

/// Runs every experiment of [`EXPERIMENTS`] at the scale of `options`, writing one line per
/// run to `log` (progress).
pub fn reproduce(options: &Options, log: &dyn Fn(&str)) -> Result<Reproduction, Error> {
    // Invariant: `Part::All` always ends with the report.
    let report = reproduce_part(options, Checkpoints::default(), Part::All, log, &Silent)?;
    Ok(report.expect("the whole chapter has a report"))
}

/// [`reproduce`] with `checkpoints` (pairs already run are taken from them, new ones are
/// appended to them as they finish) and only `part` of the runs; the report unless `part`
/// is a shard. `watch` may stop it ([`Progress::cancelled`], asked between batches of
/// rollouts; the pairs finished stay in the checkpoints).
pub fn reproduce_part(
    options: &Options,
    checkpoints: Checkpoints,
    part: Part,
    log: &dyn Fn(&str),
    watch: &dyn Progress,
) -> Result<Option<Reproduction>, Error> {
    options.check()?;
    let started = std::time::Instant::now();
    let experiments = selected(options);
    let mut runner = Runner::new(options, &experiments, checkpoints, part != Part::Collected, watch)?;
    log(&format!("reproduce: {} runs (preset × seed, each under both controllers)", runner.total));
    if part != Part::Collected {
        let threads = rayon::current_num_threads();
        let mut seconds = runner.estimate()? / threads as f64;
        if let Part::Shard(shard) = part {
            seconds /= shard.count as f64;
        }
        log(&format!(
            "reproduce: about {} on {threads} threads for the runs not in runs.jsonl (a rough estimate: docs/sweep.md, Estimates)",
            crate::estimate::human(seconds)
        ));
    }
    if let Part::Shard(shard) = part {
        let pairs = runner.pairs.clone();
        let mine: Vec<_> = pairs.iter().enumerate().filter(|(i, _)| shard.contains(*i)).collect();
        log(&format!("shard {}/{}: {} of them", shard.index, shard.count, mine.len()));
        for (_, &(experiment, variant, seed)) in mine {
            runner.run(experiment, variant, Arm::Thesis, seed, log)?;
        }
        return Ok(None);
    }
    let mut out = Vec::new();
    for experiment in experiments {
        let before = runner.busy_seconds;
        let mut variants = Vec::new();
        for &variant in experiment.variants {
            let mut arm_runs = Vec::new();
            for arm in Arm::BOTH {
                let runs: Vec<Rc<SeedRun>> = options
                    .seeds_of(experiment.runs)
                    .map(|seed| runner.run(experiment, variant, arm, seed, log))
                    .collect::<Result<_, _>>()?;
                arm_runs.push(ArmResult::new(arm, runs));
            }
            // Invariant: the loop above pushed one result per arm of `Arm::BOTH`, two.
            let best = arm_runs.pop().expect("two arms");
            let thesis = arm_runs.pop().expect("two arms");
            variants.push(VariantResult { variant, thesis, best });
        }
        let measured = Measured { variants };
        let (matches, why) = (experiment.judge)(&measured, Arm::Thesis);
        let (matches_best, why_best) = (experiment.judge)(&measured, Arm::Best);
        let wall_seconds = runner.busy_seconds - before;
        out.push(ExperimentResult { experiment, measured, matches, why, matches_best, why_best, wall_seconds });
    }
    Ok(Some(Reproduction {
        options: options.clone(),
        experiments: out,
        wall_seconds: started.elapsed().as_secs_f64(),
        run_seconds: runner.busy_seconds,
    }))
}

/// One (preset, seed) pair of a chapter: what a shard or a remote worker runs.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct PairSpec {
    /// Its place in [`pairs`]' order.
    pub index: usize,
    /// The experiment that first uses it.
    pub experiment: &'static str,
    pub preset: &'static str,
    pub seed: u64,
    /// The run id its checkpoint line is known by ([`PairRow::key`]).
    pub key: String,
}

/// Every (preset, seed) pair `options` runs, in the order experiments first use them (the
/// order `--shard` splits).
pub fn pairs(options: &Options) -> Result<Vec<PairSpec>, Error> {
    options.check()?;
    let experiments = selected(options);
    let runner = Runner::new(options, &experiments, Checkpoints::default(), false, &Silent)?;
    Ok(runner
        .pairs
        .iter()
        .enumerate()
        .map(|(index, &(e, v, seed))| PairSpec {
            index,
            experiment: e.id,
            preset: v.preset,
            seed,
            key: crate::sweep::run_id(&options.apply(&runner.presets[v.preset], seed)),
        })
        .collect())
}

/// Runs pair `index` of [`pairs`] (both arms) and returns its checkpoint line (one JSON line
/// with its newline): a remote worker's share of a chapter, appended by the caller to the
/// `runs.jsonl` that `--collect` reads. `watch` may stop it between batches.
pub fn run_pair(options: &Options, index: usize, watch: &dyn Progress) -> Result<String, Error> {
    options.check()?;
    let experiments = selected(options);
    let mut runner = Runner::new(options, &experiments, Checkpoints::in_memory(), true, watch)?;
    let &(e, v, seed) = runner.pairs.get(index).ok_or_else(|| {
        Error::Config(ConfigError::Invalid { key: "pair", reason: format!("no pair {index} in this chapter") })
    })?;
    runner.run(e, v, Arm::Thesis, seed, &|_| {})?;
    Ok(runner.checkpoints.take_lines().concat())
}

/// The experiments of `options.only` (all when empty).
fn selected(options: &Options) -> Vec<&'static Experiment> {
    EXPERIMENTS.iter().filter(|e| options.only.is_empty() || options.only.iter().any(|id| id == e.id)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_parses_and_every_variant_names_one() {
        for &(name, text) in experiments::PRESETS {
            let c = Config::from_toml_str(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            c.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
            let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/{name}.toml"));
            assert_eq!(std::fs::read_to_string(file).unwrap(), text, "{name} is the file in configs/");
        }
        for e in EXPERIMENTS {
            for v in e.variants {
                assert!(experiments::PRESETS.iter().any(|p| p.0 == v.preset), "{}: {}", e.id, v.preset);
            }
        }
    }

    #[test]
    fn the_best_arm_changes_the_controller_only() {
        let (_, text) = experiments::PRESETS.iter().find(|p| p.0 == "fig4.5-double-pendulum-pd-clip").unwrap();
        let thesis = Config::from_toml_str(text).unwrap();
        let best = Arm::Best.config(&thesis).unwrap().config().clone();
        let default = Config::embedded();
        assert_eq!(best.control.law, default.control.law);
        assert_eq!(best.control.pd_reference, default.control.pd_reference);
        assert_eq!(best.control.pd_gain_scale, default.control.pd_gain_scale);
        assert_eq!(best.control.clip_mode, default.control.clip_mode);
        assert_eq!((best.control.pd, best.control.clip), (thesis.control.pd, thesis.control.clip));
        let mut same = best.clone();
        same.control = thesis.control.clone();
        same.rollouts.online_excitation = thesis.rollouts.online_excitation;
        assert_eq!(format!("{same:?}"), format!("{thesis:?}"));
        assert_eq!(format!("{:?}", Arm::Thesis.config(&thesis).unwrap().config()), format!("{thesis:?}"));
    }

    #[test]
    fn identical_marginals_are_no_gap_apart() {
        let mu = vec![vec![0.0, 1.0]; 3];
        let sd = vec![vec![0.5, 0.25]; 3];
        assert_eq!(experiments::marginal_gap((&mu, &sd), (&mu, &sd)), 0.0);
        let shifted: Vec<Vec<f64>> = mu.iter().map(|r| vec![r[0] + 0.5, r[1]]).collect();
        // Joint 1 is off by one σ̄ everywhere, joint 2 not at all: a mean of 0.5.
        assert!((experiments::marginal_gap((&mu, &sd), (&shifted, &sd)) - 0.5).abs() < 1e-15);
    }
}
