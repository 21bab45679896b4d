//! Sweeps (`promp-rollout sweep`, Python's `promp_rollout.sweep`; docs/sweep.md): many
//! `batch-eval` runs from one grid file, each point a set of dotted settings onto a base
//! configuration, every result a line of `runs.jsonl`.
//!
//! A run is one resolved configuration and is deterministic, so a run is known by its
//! [`runs::run_id`] and re-running it is idempotent: `--resume` skips what `runs.jsonl`
//! already holds, `--shard I/N` takes every N-th point, and `--collect` merges the
//! `runs.jsonl` of several directories. [`results`] derives `results.csv` and `sweep.svg`.

pub mod grid;
pub mod results;
pub mod runs;

pub use grid::{Grid, Point};
pub use runs::{RUNS_FILE, Row, RunLog, Status, run_id};

use crate::Error;
use crate::config::{Config, Setting};
use crate::eval::{Engines, Progress};
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("grid: {0}")]
    Grid(String),
    #[error("cannot read {path}: {reason}")]
    Read { path: String, reason: String },
    /// A point whose configuration is not valid; `index` counts from 0 in expansion order.
    #[error("point {index} ({point}): {reason}")]
    Point { index: usize, point: String, reason: String },
    #[error("{path} already holds {rows} runs: --resume to continue it, --force to start it over")]
    Exists { path: String, rows: usize },
    #[error("{path} is being written by another sweep")]
    Busy { path: String },
    /// `--collect` into a directory that holds runs, without `--force`.
    #[error(
        "{path} already holds {rows} runs: --force merges the collected runs into it by run id (keeping the others)"
    )]
    CollectInto { path: String, rows: usize },
    #[error("expected I/N with 1 <= I <= N (e.g. 2/4), got {0}")]
    Shard(String),
    /// A run `--collect` needs that no collected directory holds.
    #[error("{0}: no collected directory holds this run (a shard not run, or another scale or --set)")]
    Missing(String),
}

impl SweepError {
    /// The error with the grid file's name in front.
    fn in_file(self, path: &Path) -> Self {
        match self {
            SweepError::Grid(reason) => SweepError::Grid(format!("{}: {reason}", path.display())),
            e => e,
        }
    }
}

/// `value` as a settings value prints (`5`, `true`, `"weighted"` as `weighted`).
pub fn show_value(value: &toml::Value) -> String {
    match value {
        toml::Value::String(s) => s.clone(),
        v => v.to_string(),
    }
}

/// `key=value key=value`, a point as one line.
pub fn show_point(point: &Point) -> String {
    if point.is_empty() {
        return "the base".into();
    }
    point.iter().map(|(k, v)| format!("{k}={}", show_value(v))).collect::<Vec<_>>().join(" ")
}

/// A point's settings as a JSON object (the `point` of a row).
fn point_json(point: &Point) -> serde_json::Map<String, serde_json::Value> {
    // Invariant: a TOML value (no datetimes in a grid that parsed into a valid config) is JSON.
    point.iter().map(|(k, v)| (k.clone(), serde_json::to_value(v).unwrap_or(serde_json::Value::Null))).collect()
}

/// One point of a plan: its place, identity, settings and resolved configuration.
#[derive(Clone, Debug)]
pub struct Planned {
    /// Position in the grid's expansion (0-based).
    pub index: usize,
    pub run_id: String,
    pub point: Point,
    /// The base with `[set]` and the point merged on (validated).
    pub config: Config,
}

impl Planned {
    /// The point as one JSON object (`index`, `run_id`, `point`, `config`): what a remote
    /// worker needs to run it ([`Planned::from_json`]).
    pub fn to_json(&self) -> String {
        let config = serde_json::to_value(&self.config).unwrap_or(serde_json::Value::Null);
        serde_json::json!({"index": self.index, "run_id": self.run_id, "point": point_json(&self.point), "config": config})
            .to_string()
    }

    /// The point [`Planned::to_json`] wrote; its configuration is validated again and its
    /// `run_id` must be the one recomputed here (the same crate version on both ends).
    pub fn from_json(text: &str) -> Result<Self, Error> {
        let bad = |reason: String| SweepError::Grid(format!("a planned point: {reason}"));
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        let index = v["index"].as_u64().ok_or_else(|| bad("no index".into()))? as usize;
        let given = v["run_id"].as_str().ok_or_else(|| bad("no run_id".into()))?;
        let point = v["point"]
            .as_object()
            .ok_or_else(|| bad("no point".into()))?
            .iter()
            .map(|(k, v)| Ok((k.clone(), toml::Value::try_from(v).map_err(|e| bad(e.to_string()))?)))
            .collect::<Result<Point, SweepError>>()?;
        let config = Config::from_json_str(&v["config"].to_string())?;
        config.validate()?;
        let run_id = run_id(&config);
        if run_id != given {
            return Err(bad(format!(
                "run id {given} was planned, {run_id} resolved here: the planner and this worker run different \
                 versions of promp-rollout"
            ))
            .into());
        }
        Ok(Self { index, run_id, point, config })
    }
}

/// Every point of a grid, expanded, resolved and validated before any run.
#[derive(Clone, Debug)]
pub struct Plan {
    pub grid: Grid,
    pub points: Vec<Planned>,
    /// The memory estimate of the largest run, in bytes ([`crate::tasks::batch_eval_bytes`]).
    pub run_bytes: f64,
}

impl Plan {
    /// The plan of `grid` onto `base` (its own `base` file, or the embedded default when
    /// `None`): each point's configuration validated, the first bad one an error naming it.
    pub fn new(grid: Grid, base: Option<Config>) -> Result<Self, Error> {
        let base = match (base, &grid.base) {
            (Some(c), _) => c,
            (None, Some(path)) => Config::from_file(path)?,
            (None, None) => Config::embedded(),
        };
        let mut shared = base;
        shared.set(&grid.set).map_err(|e| SweepError::Grid(format!("[set]: {e}")))?;
        let mut points = Vec::new();
        let mut run_bytes: f64 = 0.0;
        let mut ids = HashMap::new();
        for (index, point) in grid.points()?.into_iter().enumerate() {
            let fail = |reason: String| SweepError::Point { index, point: show_point(&point), reason };
            let settings: Vec<Setting> = point
                .iter()
                .map(|(k, v)| Setting::new(k, v.clone()))
                .collect::<Result<_, _>>()
                .map_err(|e| fail(e.to_string()))?;
            let mut config = shared.clone();
            config.set(&settings).map_err(|e| fail(e.to_string()))?;
            let valid = config.validate().map_err(|e| fail(e.to_string()))?;
            run_bytes = run_bytes.max(crate::tasks::batch_eval_bytes(&valid));
            let run_id = run_id(&config);
            if let Some(other) = ids.insert(run_id.clone(), index) {
                return Err(fail(format!("the same run as point {other}: a key varied to no effect")).into());
            }
            points.push(Planned { index, run_id, point, config });
        }
        Ok(Self { grid, points, run_bytes })
    }
}

/// Which part of a plan one process runs: the points whose index is `index − 1` modulo
/// `count` (1-based `I/N`, as SLURM's array ids `1..=N`), so that `N` shards are disjoint,
/// cover the plan and are balanced within one point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub fn contains(&self, point: usize) -> bool {
        point % self.count == self.index - 1
    }
}

impl std::str::FromStr for Shard {
    type Err = SweepError;
    fn from_str(s: &str) -> Result<Self, SweepError> {
        let bad = || SweepError::Shard(s.to_string());
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

/// What to do with a directory whose `runs.jsonl` already holds runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Existing {
    /// Refuse ([`SweepError::Exists`]).
    Refuse,
    /// Skip the runs it holds (`--resume`).
    Resume,
    /// Start it over, empty (`--force`).
    Restart,
}

/// How to run a plan.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Runs at a time (each run's rollouts share the same thread pool).
    pub jobs: usize,
    pub shard: Option<Shard>,
    pub existing: Existing,
    /// Run again the points whose last row is an error (else an error row counts as done).
    pub retry_failed: bool,
}

/// Progress of a sweep: the runs to do, then each row as it is appended.
pub trait SweepProgress: Sync {
    fn start(&self, _todo: usize, _done: usize, _total: usize) {}
    fn finished(&self, _row: &Row) {}
    /// Whether to stop: asked before each run and by each run between its batches.
    fn cancelled(&self) -> bool {
        false
    }
    /// Most rollouts per offline batch of a run, so that [`SweepProgress::cancelled`] is
    /// asked often enough ([`Progress::max_batch`]; the numbers do not depend on it).
    fn max_batch(&self) -> Option<usize> {
        None
    }
}

/// No progress reporting.
pub struct Quiet;
impl SweepProgress for Quiet {}

/// A run's [`Progress`]: only the sweep's cancellation.
struct RunProgress<'a>(&'a dyn SweepProgress);
impl Progress for RunProgress<'_> {
    fn cancelled(&self) -> bool {
        self.0.cancelled()
    }
    fn max_batch(&self) -> Option<usize> {
        self.0.max_batch()
    }
}

/// Runs one point on the configured engine: its row, an error row when the run failed. The
/// caller's cancellation is the only error.
pub fn run_point(point: &Planned, progress: &dyn SweepProgress) -> Result<Row, Error> {
    let (status, error, summary) = match crate::tasks::run(&point.config, Engines::Configured, &RunProgress(progress)) {
        Ok(ev) => {
            let summary =
                serde_json::to_value(ev.summary()).map_err(|e| crate::report::ReportError::Json(e.to_string()))?;
            (Status::Ok, None, Some(summary))
        }
        Err(Error::Cancelled) => return Err(Error::Cancelled),
        Err(e) => (Status::Error, Some(e.to_string()), None),
    };
    Ok(Row {
        run_id: point.run_id.clone(),
        index: point.index,
        point: point_json(&point.point),
        status,
        error,
        summary,
        host: runs::host(),
        version: env!("CARGO_PKG_VERSION").into(),
    })
}

/// Per run id, the row that counts: a finished one over an error, a later one over an
/// earlier one of the same status.
pub fn latest(rows: Vec<Row>) -> HashMap<String, Row> {
    let mut out: HashMap<String, Row> = HashMap::new();
    for row in rows {
        match out.get(&row.run_id) {
            Some(old) if old.ok() && !row.ok() => {}
            _ => {
                out.insert(row.run_id.clone(), row);
            }
        }
    }
    out
}

/// What a local sweep did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Outcome {
    /// Points of this shard (all of them without one).
    pub total: usize,
    /// Already in `runs.jsonl` before this call.
    pub skipped: usize,
    pub ran: usize,
    /// Of `ran`, the error rows.
    pub failed: usize,
}

/// The points of `plan` (in `options.shard`) that `dir/runs.jsonl` does not hold yet, after
/// the `options.existing` check, and how many it holds.
pub fn todo<'p>(plan: &'p Plan, dir: &Path, options: &SweepOptions) -> Result<(Vec<&'p Planned>, usize), Error> {
    let (rows, _) = runs::read(dir)?;
    if !rows.is_empty() && options.existing == Existing::Refuse {
        return Err(SweepError::Exists { path: dir.join(RUNS_FILE).display().to_string(), rows: rows.len() }.into());
    }
    let rows = if options.existing == Existing::Restart { Vec::new() } else { rows };
    let done: HashSet<String> =
        latest(rows).into_values().filter(|r| r.ok() || !options.retry_failed).map(|r| r.run_id).collect();
    let mine: Vec<&Planned> =
        plan.points.iter().filter(|p| options.shard.is_none_or(|s| s.contains(p.index))).collect();
    let total = mine.len();
    let todo: Vec<&Planned> = mine.into_iter().filter(|p| !done.contains(&p.run_id)).collect();
    let skipped = total - todo.len();
    Ok((todo, skipped))
}

/// Runs the points of `plan` that `dir/runs.jsonl` lacks, `options.jobs` at a time in the
/// current rayon pool (a run's own rollouts run in the same pool, so the cores are never
/// oversubscribed; the numbers do not depend on the schedule), appending each row as it
/// finishes; then writes `results.csv` and `sweep.svg` ([`results::write`]).
pub fn run(plan: &Plan, dir: &Path, options: &SweepOptions, progress: &dyn SweepProgress) -> Result<Outcome, Error> {
    let jobs = options.jobs.max(1);
    crate::limits::check_memory(format!("{jobs} runs at a time (--jobs)"), plan.run_bytes * jobs as f64)?;
    // The lock first, then the plan: a second writer is refused before it reads the log.
    let mut log = RunLog::open(dir, false)?;
    let (todo, skipped) = todo(plan, dir, options)?;
    if options.existing == Existing::Restart {
        log.replace("")?;
    }
    progress.start(todo.len(), skipped, todo.len() + skipped);
    let next = AtomicUsize::new(0);
    let (ran, failed) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let stop = AtomicBool::new(false);
    let first_error: Mutex<Option<Error>> = Mutex::new(None);
    let fail = |e: Error| {
        stop.store(true, Ordering::SeqCst);
        first_error.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(e);
    };
    rayon::scope(|s| {
        for _ in 0..jobs.min(todo.len()) {
            s.spawn(|_| {
                loop {
                    if stop.load(Ordering::SeqCst) {
                        return;
                    }
                    if progress.cancelled() {
                        return fail(Error::Cancelled);
                    }
                    let Some(point) = todo.get(next.fetch_add(1, Ordering::SeqCst)) else { return };
                    match run_point(point, progress).and_then(|row| log.append(&row).map(|()| row).map_err(Error::from))
                    {
                        Ok(row) => {
                            ran.fetch_add(1, Ordering::SeqCst);
                            if !row.ok() {
                                failed.fetch_add(1, Ordering::SeqCst);
                            }
                            progress.finished(&row);
                        }
                        Err(e) => return fail(e),
                    }
                }
            });
        }
    });
    drop(log);
    if let Some(e) = first_error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    results::write(plan, dir, options.shard)?;
    Ok(Outcome { total: todo.len() + skipped, skipped, ran: ran.into_inner(), failed: failed.into_inner() })
}

/// What `--collect` found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Collected {
    /// Points of the plan with a row (finished or failed).
    pub found: usize,
    pub failed: usize,
    /// Points of the plan with no row in any directory.
    pub missing: usize,
}

/// Merges the `runs.jsonl` of `from` (shards, or machines that ran parts of `plan`) into
/// `out`: the row that counts of every point of the plan ([`latest`]), in plan order, then
/// `results.csv` and `sweep.svg`. Rows of other grids in `from` are left out.
///
/// `out`'s log is locked first, as every writer's ([`RunLog`]): a sweep running there is not
/// overwritten. If it holds rows, `merge` must be set ([`SweepError::CollectInto`]
/// otherwise); they then take part in the merge like the collected ones, and its rows of
/// other grids are kept, after the plan's.
pub fn collect(plan: &Plan, from: &[PathBuf], out: &Path, merge: bool) -> Result<Collected, Error> {
    for dir in from {
        if !dir.join(RUNS_FILE).is_file() {
            return Err(SweepError::Read {
                path: dir.join(RUNS_FILE).display().to_string(),
                reason: "no such file (--collect takes directories that sweeps wrote)".into(),
            }
            .into());
        }
    }
    let mut log = RunLog::open(out, false)?;
    let (mut rows, _) = runs::read(out)?;
    if !rows.is_empty() && !merge {
        return Err(
            SweepError::CollectInto { path: out.join(RUNS_FILE).display().to_string(), rows: rows.len() }.into()
        );
    }
    let kept_order: Vec<String> = rows.iter().map(|r| r.run_id.clone()).collect();
    for dir in from {
        // The output among the inputs is read once.
        if same_dir(dir, out) {
            continue;
        }
        rows.extend(runs::read(dir)?.0);
    }
    let mut latest = latest(rows);
    let mut text = String::new();
    let (mut found, mut failed) = (0, 0);
    let mut line = |row: &Row| -> Result<(), Error> {
        text.push_str(&serde_json::to_string(row).map_err(|e| crate::report::ReportError::Json(e.to_string()))?);
        text.push('\n');
        Ok(())
    };
    for p in &plan.points {
        if let Some(row) = latest.remove(&p.run_id) {
            found += 1;
            failed += usize::from(!row.ok());
            line(&row)?;
        }
    }
    let mut others = HashSet::new();
    for id in kept_order {
        if let Some(row) = latest.remove(&id).filter(|_| others.insert(id.clone())) {
            line(&row)?;
        }
    }
    log.replace(&text)?;
    drop(log);
    results::write(plan, out, None)?;
    Ok(Collected { found, failed, missing: plan.points.len() - found })
}

/// Whether `a` and `b` name the same existing directory.
fn same_dir(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}

#[cfg(test)]
mod tests;
