//! The runner of `reproduce`: (preset, seed) pairs run on demand under both arms, taken
//! from the checkpoints where they hold them, appended to them as they finish.

use super::{Arm, Checkpoints, Experiment, Options, PairRow, SavedEvaluation, SeedRun, Variant, experiments};
use crate::Error;
use crate::config::{Config, ConfigError};
use crate::engine::{Engine, LaneEngine};
use crate::eval::{self, Prepared, Progress, RunData};
use std::collections::HashMap;
use std::rc::Rc;
use std::time::Instant;

/// Runs (preset, seed) pairs on demand, both arms at once, and keeps them for reuse.
pub(super) struct Runner<'a> {
    pub(super) options: &'a Options,
    pub(super) presets: HashMap<&'static str, Config>,
    pub(super) done: HashMap<(&'static str, u64, Arm), Rc<SeedRun>>,
    /// Every pair, in the order the experiments first use it (what shards split).
    pub(super) pairs: Vec<(&'static Experiment, Variant, u64)>,
    pub(super) total: usize,
    /// Seconds of the runs made (or, restored, made when they were checkpointed).
    pub(super) busy_seconds: f64,
    pub(super) checkpoints: Checkpoints,
    /// Whether a pair that no checkpoint holds may be run (not when collecting).
    pub(super) may_run: bool,
    /// Asked between batches whether to stop.
    pub(super) watch: &'a dyn Progress,
}

impl<'a> Runner<'a> {
    pub(super) fn new(
        options: &'a Options,
        experiments: &[&'static Experiment],
        checkpoints: Checkpoints,
        may_run: bool,
        watch: &'a dyn Progress,
    ) -> Result<Self, Error> {
        let presets = Self::presets(options)?;
        let mut seen = std::collections::HashSet::new();
        let mut pairs = Vec::new();
        for &e in experiments {
            for &v in e.variants {
                for s in options.seeds_of(e.runs) {
                    if seen.insert((v.preset, s)) {
                        pairs.push((e, v, s));
                    }
                }
            }
        }
        let total = pairs.len();
        Ok(Self {
            options,
            presets,
            done: HashMap::new(),
            pairs,
            total,
            busy_seconds: 0.0,
            checkpoints,
            may_run,
            watch,
        })
    }

    /// Core-seconds the pairs not in the checkpoints should take ([`crate::estimate`]): both
    /// arms' rollouts, the model's fit once (the arms share it, unless online).
    pub(super) fn estimate(&self) -> Result<f64, Error> {
        let mut total = 0.0;
        for &(_, variant, seed) in &self.pairs {
            let Some(preset) = self.presets.get(variant.preset) else { continue };
            let thesis = self.options.apply(preset, seed);
            if self.checkpoints.holds(&crate::sweep::run_id(&thesis)) {
                continue;
            }
            for (i, a) in Arm::BOTH.into_iter().enumerate() {
                let cost = crate::estimate::cost(&a.config(&thesis)?);
                total += cost.rollouts + if i == 0 || thesis.rollouts.online { cost.fit } else { 0.0 };
            }
        }
        Ok(total)
    }

    /// Every preset with `options.set` merged on.
    pub(super) fn presets(options: &Options) -> Result<HashMap<&'static str, Config>, Error> {
        let mut presets = HashMap::new();
        let settings = options.set.iter().map(|s| s.parse()).collect::<Result<Vec<crate::config::Setting>, _>>()?;
        for &(name, text) in experiments::PRESETS {
            let mut config = Config::from_toml_str(text).map_err(|e| preset_error(name, e))?;
            config.set(&settings).map_err(|e| preset_error(name, e))?;
            presets.insert(name, config);
        }
        Ok(presets)
    }

    pub(super) fn run(
        &mut self,
        experiment: &Experiment,
        variant: Variant,
        arm: Arm,
        seed: u64,
        log: &dyn Fn(&str),
    ) -> Result<Rc<SeedRun>, Error> {
        if let Some(r) = self.done.get(&(variant.preset, seed, arm)) {
            return Ok(r.clone());
        }
        let started = Instant::now();
        let preset = self.presets.get(variant.preset).ok_or_else(|| {
            preset_error(variant.preset, ConfigError::Invalid { key: "preset", reason: "not compiled in".into() })
        })?;
        let thesis = self.options.apply(preset, seed);
        let key = crate::sweep::run_id(&thesis);
        if let Some(row) = self.checkpoints.take(&key) {
            self.busy_seconds += row.seconds.iter().sum::<f64>();
            for (a, saved) in [(Arm::Thesis, row.thesis), (Arm::Best, row.best)] {
                self.done.insert((variant.preset, seed, a), Rc::new(SeedRun { seed, evaluation: saved.restore() }));
            }
            log(&format!(
                "[{:>3}/{}] {:<8} {:<32} seed {:>2}: from runs.jsonl",
                self.done.len() / 2,
                self.total,
                experiment.id,
                variant.preset,
                seed
            ));
            return Ok(self.done[&(variant.preset, seed, arm)].clone());
        }
        if !self.may_run {
            return Err(crate::sweep::SweepError::Missing(format!("{} seed {seed}", variant.preset)).into());
        }
        let valid = thesis.validate()?;
        let prep = Prepared::new(&valid, RunData::default())?;
        let mut model = prep.model(&valid)?;
        let fitted = started.elapsed().as_secs_f64();
        let make = |t: &_| -> Result<Box<dyn Engine>, _> { Ok(Box::new(LaneEngine::new(t))) };
        let mut walls = Vec::new();
        // The arms share the model learned above; an online second arm learns its own.
        let mut fit_seconds = fitted;
        for a in Arm::BOTH {
            let config = a.config(&thesis)?;
            let control = eval::control_settings(&config, prep.learning_demos(), &prep.promp)?;
            let t = Instant::now();
            if a != Arm::Thesis && config.rollouts.online {
                // The thesis' arm taught the model its rollouts: start again from the demonstrations.
                model = prep.model(&config)?;
                fit_seconds = t.elapsed().as_secs_f64();
            }
            let mut evaluation = eval::evaluate(&config, &prep, &control, &mut model, &make, &Stop(self.watch))?;
            (evaluation.fit_seconds, evaluation.wall_seconds) = (fit_seconds, fit_seconds + evaluation.wall_seconds);
            fit_seconds = 0.0;
            walls.push(t.elapsed().as_secs_f64());
            self.done.insert((variant.preset, seed, a), Rc::new(SeedRun { seed, evaluation }));
        }
        self.busy_seconds += started.elapsed().as_secs_f64();
        if self.checkpoints.is_writing() {
            // The figures draw the single rollouts of seed 1 only.
            let saved = |a| SavedEvaluation::of(&self.done[&(variant.preset, seed, a)].evaluation, seed == 1);
            self.checkpoints.append(&PairRow {
                key,
                preset: variant.preset.to_string(),
                seed,
                seconds: [fitted, walls[0], walls[1]],
                thesis: saved(Arm::Thesis),
                best: saved(Arm::Best),
                host: crate::sweep::runs::host(),
                version: env!("CARGO_PKG_VERSION").into(),
            })?;
        }
        log(&format!(
            "[{:>3}/{}] {:<8} {:<32} seed {:>2}: model {:.1} s, thesis' controller {:.1} s, project's {:.1} s",
            self.done.len() / 2,
            self.total,
            experiment.id,
            variant.preset,
            seed,
            fitted,
            walls[0],
            walls[1]
        ));
        // Both arms of this (preset, seed) were inserted just above.
        Ok(self.done[&(variant.preset, seed, arm)].clone())
    }
}

/// Only the cancellation of a [`Progress`] (a run's rollout counts are not the chapter's).
struct Stop<'a>(&'a dyn Progress);
impl Progress for Stop<'_> {
    fn cancelled(&self) -> bool {
        self.0.cancelled()
    }
    fn max_batch(&self) -> Option<usize> {
        self.0.max_batch()
    }
}

fn preset_error(name: &str, e: ConfigError) -> Error {
    Error::Config(ConfigError::Invalid { key: "preset", reason: format!("configs/{name}.toml: {e}") })
}
