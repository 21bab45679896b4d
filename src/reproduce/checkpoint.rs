//! `reproduce`'s checkpoints: each (preset, seed) pair, both arms, appended to
//! `DIR/runs.jsonl` as it finishes, so that `--resume` continues an interrupted chapter,
//! `--shard I/N` runs a part of it on each machine and `--collect` writes the report of the
//! parts, equal to the report of one run.
//!
//! A line holds what the report reads of an [`Evaluation`]: the metrics, moments, curves and
//! learned marginals of every run, and the single rollouts of seed 1 (the only ones drawn).
//! A NaN (a rollout after it diverged) is `null`.

use crate::Error;
use crate::config::Config;
use crate::engine::Trajectory;
use crate::eval::{CurvePoint, Evaluation, Run};
use crate::metrics::RunMetrics;
use crate::sweep::{RunLog, SweepError};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The checkpoint file in a `reproduce` output directory.
pub const CHECKPOINTS: &str = "runs.jsonl";

fn nan_to_null(v: &[f64]) -> Vec<Option<f64>> {
    v.iter().map(|x| x.is_finite().then_some(*x)).collect()
}

fn null_to_nan(v: &[Option<f64>]) -> Vec<f64> {
    v.iter().map(|x| x.unwrap_or(f64::NAN)).collect()
}

fn rows_to_null(v: &[Vec<f64>]) -> Vec<Vec<Option<f64>>> {
    v.iter().map(|r| nan_to_null(r)).collect()
}

fn rows_to_nan(v: &[Vec<Option<f64>>]) -> Vec<Vec<f64>> {
    v.iter().map(|r| null_to_nan(r)).collect()
}

#[derive(Serialize, Deserialize)]
struct SavedTrajectory {
    rollout: usize,
    states: Vec<Option<f64>>,
    controls: Vec<Option<f64>>,
    diverged: bool,
}

#[derive(Serialize, Deserialize)]
struct SavedRun {
    model: String,
    metrics: RunMetrics,
    /// The reproduced moments (`metrics.mean`, `metrics.std`, not in `summary.json`).
    mean: Vec<Vec<Option<f64>>>,
    std: Vec<Vec<Option<f64>>>,
    trajectories: Vec<SavedTrajectory>,
    curve: Vec<CurvePoint>,
    wall_seconds: f64,
    backend: String,
    adapter: Option<String>,
}

impl SavedRun {
    fn of(run: &Run, trajectories: bool) -> Self {
        let kept = if trajectories { run.trajectories.as_slice() } else { &[] };
        Self {
            model: run.model.clone(),
            metrics: run.metrics.clone(),
            mean: rows_to_null(&run.metrics.mean),
            std: rows_to_null(&run.metrics.std),
            trajectories: kept
                .iter()
                .map(|t| SavedTrajectory {
                    rollout: t.rollout,
                    states: nan_to_null(&t.states),
                    controls: nan_to_null(&t.controls),
                    diverged: t.diverged,
                })
                .collect(),
            curve: run.curve.clone(),
            wall_seconds: run.wall_seconds,
            backend: run.backend.clone(),
            adapter: run.adapter.clone(),
        }
    }

    fn restore(self) -> Run {
        let mut metrics = self.metrics;
        (metrics.mean, metrics.std) = (rows_to_nan(&self.mean), rows_to_nan(&self.std));
        Run {
            model: self.model,
            metrics,
            trajectories: self
                .trajectories
                .into_iter()
                .map(|t| Trajectory {
                    rollout: t.rollout,
                    states: null_to_nan(&t.states),
                    controls: null_to_nan(&t.controls),
                    diverged: t.diverged,
                })
                .collect(),
            curve: self.curve,
            wall_seconds: self.wall_seconds,
            backend: self.backend,
            adapter: self.adapter,
        }
    }
}

/// What the report reads of one [`Evaluation`].
#[derive(Serialize, Deserialize)]
pub struct SavedEvaluation {
    config: Config,
    times: Vec<f64>,
    dof: usize,
    learned_mean: Vec<Vec<Option<f64>>>,
    learned_std: Vec<Vec<Option<f64>>>,
    main: SavedRun,
    baseline: Option<SavedRun>,
    plain: Option<SavedRun>,
    reference: Option<SavedRun>,
    clip_limits: Option<Vec<f64>>,
    clamped_steps: usize,
    /// Absent in checkpoints written before the plan law (then 0).
    #[serde(default)]
    plan_rank: usize,
    #[serde(default)]
    plan_dropped_variance: f64,
    most_negative_eig: f64,
    fit_seconds: f64,
    wall_seconds: f64,
}

impl SavedEvaluation {
    /// `ev` to keep; its single rollouts only when `trajectories` (the figures draw seed 1's).
    pub fn of(ev: &Evaluation, trajectories: bool) -> Self {
        let run = |r: &Option<Run>| r.as_ref().map(|r| SavedRun::of(r, trajectories));
        Self {
            config: ev.config.clone(),
            times: ev.times.clone(),
            dof: ev.dof,
            learned_mean: rows_to_null(&ev.learned_mean),
            learned_std: rows_to_null(&ev.learned_std),
            main: SavedRun::of(&ev.main, trajectories),
            baseline: run(&ev.baseline),
            plain: run(&ev.plain),
            reference: run(&ev.reference),
            clip_limits: ev.clip_limits.clone(),
            clamped_steps: ev.clamped_steps,
            plan_rank: ev.plan_rank,
            plan_dropped_variance: ev.plan_dropped_variance,
            most_negative_eig: ev.most_negative_eig,
            fit_seconds: ev.fit_seconds,
            wall_seconds: ev.wall_seconds,
        }
    }

    pub fn restore(self) -> Evaluation {
        Evaluation {
            config: self.config,
            times: self.times,
            dof: self.dof,
            learned_mean: rows_to_nan(&self.learned_mean),
            learned_std: rows_to_nan(&self.learned_std),
            main: self.main.restore(),
            baseline: self.baseline.map(SavedRun::restore),
            plain: self.plain.map(SavedRun::restore),
            reference: self.reference.map(SavedRun::restore),
            clip_limits: self.clip_limits,
            clamped_steps: self.clamped_steps,
            plan_rank: self.plan_rank,
            plan_dropped_variance: self.plan_dropped_variance,
            most_negative_eig: self.most_negative_eig,
            fit_seconds: self.fit_seconds,
            wall_seconds: self.wall_seconds,
        }
    }
}

/// One line of the checkpoint file: a (preset, seed) pair under both arms.
#[derive(Serialize, Deserialize)]
pub struct PairRow {
    /// [`crate::sweep::run_id`] of the pair's thesis-arm configuration (the preset with the
    /// run's scale and `--set`s): a pair of another scale never counts.
    pub key: String,
    pub preset: String,
    pub seed: u64,
    /// Seconds: the demonstrations, ProMP and model, then each arm's rollouts.
    pub seconds: [f64; 3],
    pub thesis: SavedEvaluation,
    pub best: SavedEvaluation,
    pub host: String,
    pub version: String,
}

/// The pairs already run (read from checkpoint files) and the file new ones are appended to.
#[derive(Default)]
pub struct Checkpoints {
    saved: HashMap<String, PairRow>,
    log: Option<RunLog>,
    /// The lines of the pairs run, kept in memory ([`Checkpoints::in_memory`]).
    lines: Option<Vec<String>>,
}

impl Checkpoints {
    /// The pairs of every `dirs/runs.jsonl` (a later file's pair replaces an earlier one).
    pub fn read(dirs: &[PathBuf]) -> Result<Self, Error> {
        let mut saved = HashMap::new();
        for dir in dirs {
            let path = dir.join(CHECKPOINTS);
            if !path.is_file() {
                return Err(SweepError::Read {
                    path: path.display().to_string(),
                    reason: "no such file (--collect takes directories that reproduce wrote)".into(),
                }
                .into());
            }
            let (rows, _) = crate::sweep::runs::read_lines::<PairRow>(&path)?;
            saved.extend(rows.into_iter().map(|r| (r.key.clone(), r)));
        }
        Ok(Self { saved, log: None, lines: None })
    }

    /// Appends new pairs to `dir/runs.jsonl` from now on. Its pairs are kept when `resume`;
    /// otherwise a file with pairs is refused, or emptied when `restart`.
    pub fn open(mut self, dir: &Path, resume: bool, restart: bool) -> Result<Self, Error> {
        let path = dir.join(CHECKPOINTS);
        let (rows, _) = crate::sweep::runs::read_lines::<PairRow>(&path)?;
        if !rows.is_empty() && !resume && !restart {
            return Err(SweepError::Exists { path: path.display().to_string(), rows: rows.len() }.into());
        }
        if resume {
            self.saved.extend(rows.into_iter().map(|r| (r.key.clone(), r)));
        }
        self.log = Some(RunLog::open_file(&path, restart)?);
        Ok(self)
    }

    /// Whether the pair of run id `key` is held.
    pub fn holds(&self, key: &str) -> bool {
        self.saved.contains_key(key)
    }

    /// The saved pair `key`, taken out.
    pub fn take(&mut self, key: &str) -> Option<PairRow> {
        self.saved.remove(key)
    }

    /// Checkpoints that keep the lines of the pairs run in memory (a remote worker's, which
    /// returns them to the process that writes the file).
    pub fn in_memory() -> Self {
        Self { lines: Some(Vec::new()), ..Self::default() }
    }

    /// The lines kept by [`Checkpoints::in_memory`], taken out.
    pub fn take_lines(&mut self) -> Vec<String> {
        self.lines.as_mut().map(std::mem::take).unwrap_or_default()
    }

    /// Appends `row` to the file (when one is open) and to the lines in memory (when kept).
    pub fn append(&mut self, row: &PairRow) -> Result<(), Error> {
        let mut line = serde_json::to_string(row).map_err(|e| crate::report::ReportError::Json(e.to_string()))?;
        line.push('\n');
        if let Some(log) = &self.log {
            log.append_line(&line)?;
        }
        if let Some(lines) = &mut self.lines {
            lines.push(line);
        }
        Ok(())
    }

    /// Whether new pairs are kept anywhere.
    pub fn is_writing(&self) -> bool {
        self.log.is_some() || self.lines.is_some()
    }
}
