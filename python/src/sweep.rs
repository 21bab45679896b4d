//! The native half of `promp_rollout.sweep` (python/promp_rollout/_sweep.py drives the
//! backends): a grid's plan, the local sweep, one point's run for a remote worker, and the
//! run log the driver appends the workers' rows to.

use crate::interrupt::{Pool, interruptible};
use crate::{err, load_config};
use promp_rollout::files;
use promp_rollout::sweep::{self, Existing, Grid, Plan, Planned, Row, RunLog, Status, SweepOptions};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The files a sweep writes in its directory.
const OUTPUTS: [&str; 3] = [sweep::RUNS_FILE, sweep::results::RESULTS_CSV, sweep::results::SWEEP_SVG];

fn existing(resume: bool) -> Existing {
    if resume { Existing::Resume } else { Existing::Restart }
}

/// Every point of a grid, expanded, resolved and validated (`promp-rollout sweep`'s plan:
/// the same run ids).
#[pyclass(module = "promp_rollout._native", name = "SweepPlan", frozen)]
pub struct SweepPlan {
    plan: Plan,
    /// The grid and base files (the sweep's outputs must not overwrite them).
    inputs: Vec<PathBuf>,
    default_out: PathBuf,
}

impl SweepPlan {
    /// Refuses an output directory the CLI would refuse (not a directory, an output that is
    /// not a plain file, an output that is an input).
    fn check_out(&self, out: &Path) -> PyResult<()> {
        files::check_output_dir(out, &OUTPUTS).map_err(err)?;
        let inputs: Vec<&Path> =
            self.inputs.iter().map(PathBuf::as_path).chain(self.plan.grid.base.as_deref()).collect();
        for name in OUTPUTS {
            files::check_not_an_input(&out.join(name), &inputs, "out").map_err(err)?;
        }
        Ok(())
    }
}

#[pymethods]
impl SweepPlan {
    /// `grid`: a grid TOML file's path, or a dict shaped like it (`{"set": {...}, "grid":
    /// {...}, "zip": [{...}]}`, a `base` relative to the working directory); `base`: `None`
    /// (the grid's own `base`, else the embedded default), a config TOML's path, or a config dict.
    #[new]
    #[pyo3(signature = (grid, base=None))]
    fn new(py: Python<'_>, grid: &Bound<'_, PyAny>, base: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let mut inputs = Vec::new();
        let (grid, default_out) = if grid.cast::<PyDict>().is_ok() {
            let text = crate::json_text("grid", grid)?;
            (Grid::from_json_str(&text, Path::new(".")).map_err(err)?, Path::new("out").join("sweep"))
        } else {
            let path: PathBuf = grid.extract().map_err(|_| {
                err("grid must be a path to a grid TOML file or a dict shaped like one ({\"set\": {...}, \"grid\": \
                     {...}, \"zip\": [{...}]})")
            })?;
            let stem = path.file_stem().map_or_else(|| "sweep".into(), |s| s.to_string_lossy().into_owned());
            inputs.push(path.clone());
            (Grid::from_file(&path).map_err(err)?, Path::new("out").join(stem))
        };
        let base = match base {
            Some(b) if !b.is_none() => {
                if let Ok(path) = b.extract::<PathBuf>() {
                    inputs.push(path);
                }
                Some(load_config(Some(b))?)
            }
            _ => None,
        };
        let plan = py.detach(|| Plan::new(grid, base)).map_err(err)?;
        Ok(Self { plan, inputs, default_out })
    }

    /// `out/<grid file's stem>`, or `out/sweep` for a dict: the CLI's default `--out`.
    #[getter]
    fn default_out(&self) -> PathBuf {
        self.default_out.clone()
    }

    /// The run ids, in expansion order (what `promp-rollout sweep --dry-run` prints).
    #[getter]
    fn run_ids(&self) -> Vec<String> {
        self.plan.points.iter().map(|p| p.run_id.clone()).collect()
    }

    /// The varied keys (the point columns of `results.csv`).
    #[getter]
    fn keys(&self) -> Vec<String> {
        self.plan.grid.varied_keys().into_iter().map(String::from).collect()
    }

    fn __len__(&self) -> usize {
        self.plan.points.len()
    }

    /// The points `out/runs.jsonl` does not hold yet (every one when `resume` is false; an
    /// error row counts as held unless `retry_failed`), each as the JSON a worker runs
    /// (`run_point`), and how many it holds.
    #[pyo3(signature = (out, resume=true, retry_failed=false))]
    fn todo(&self, out: PathBuf, resume: bool, retry_failed: bool) -> PyResult<(Vec<String>, usize)> {
        self.check_out(&out)?;
        let options = SweepOptions { jobs: 1, shard: None, existing: existing(resume), retry_failed };
        let (todo, skipped) = sweep::todo(&self.plan, &out, &options).map_err(err)?;
        Ok((todo.into_iter().map(Planned::to_json).collect(), skipped))
    }

    /// The local sweep (`promp-rollout sweep`): the points `out/runs.jsonl` lacks, `jobs` at
    /// a time (default: the pool's threads) in the rayon pool, then `results.csv` and
    /// `sweep.svg`. Ctrl-C stops it (the finished rows stay). `progress.update(done, total,
    /// failed)` is called as runs finish. Returns (total, skipped, ran, failed).
    #[pyo3(signature = (out, resume=true, retry_failed=false, jobs=None, progress=None))]
    fn run_local(
        &self,
        py: Python<'_>,
        out: PathBuf,
        resume: bool,
        retry_failed: bool,
        jobs: Option<usize>,
        progress: Option<Bound<'_, PyAny>>,
    ) -> PyResult<(usize, usize, usize, usize)> {
        self.check_out(&out)?;
        let jobs = jobs.unwrap_or_else(rayon::current_num_threads);
        if jobs == 0 {
            return Err(err("jobs must be at least 1"));
        }
        let options = SweepOptions { jobs, shard: None, existing: existing(resume), retry_failed };
        let plan = &self.plan;
        let o = interruptible(py, progress.as_ref(), |watch| sweep::run(plan, &out, &options, watch))?;
        Ok((o.total, o.skipped, o.ran, o.failed))
    }

    /// Opens `out/runs.jsonl` for the rows of remote workers (emptied first unless `resume`),
    /// locked against other sweeps.
    #[pyo3(signature = (out, resume=true))]
    fn open_log(&self, out: PathBuf, resume: bool) -> PyResult<SweepLog> {
        self.check_out(&out)?;
        let log = RunLog::open(&out, !resume).map_err(err)?;
        let ids = self.plan.points.iter().map(|p| (p.run_id.clone(), p.index)).collect();
        Ok(SweepLog { log: Some(log), ids })
    }

    /// Writes `results.csv` and `sweep.svg` of the plan's rows in `out/runs.jsonl`.
    fn write_results(&self, py: Python<'_>, out: PathBuf) -> PyResult<()> {
        self.check_out(&out)?;
        py.detach(|| sweep::results::write(&self.plan, &out, None)).map_err(err)
    }

    /// The `runs.jsonl` line of a point (the JSON `todo` gave) whose run never came back
    /// (a crashed worker, a task its retries did not save): an error row with `message`.
    fn error_row(&self, point: &str, message: &str) -> PyResult<String> {
        let v: serde_json::Value = serde_json::from_str(point).map_err(|e| err(format!("not a planned point: {e}")))?;
        let p = v["run_id"]
            .as_str()
            .and_then(|id| self.plan.points.iter().find(|p| p.run_id == id))
            .ok_or_else(|| err("not a point of this plan"))?;
        let point = p.point.iter().map(|(k, v)| (k.clone(), serde_json::to_value(v).unwrap_or_default())).collect();
        let row = Row {
            run_id: p.run_id.clone(),
            index: p.index,
            point,
            status: Status::Error,
            error: Some(message.split_whitespace().collect::<Vec<_>>().join(" ")),
            summary: None,
            host: sweep::runs::host(),
            version: env!("CARGO_PKG_VERSION").into(),
        };
        serde_json::to_string(&row).map_err(err)
    }
}

/// A sweep's `runs.jsonl`, open for appending the rows that workers return.
#[pyclass(module = "promp_rollout._native", name = "SweepLog")]
pub struct SweepLog {
    log: Option<RunLog>,
    /// The plan's run ids and their indices.
    ids: HashMap<String, usize>,
}

#[pymethods]
impl SweepLog {
    /// Appends one row (a line `run_point` returned) and flushes it; returns its run id and
    /// whether the run finished. A line that is not a row of this plan is refused.
    fn append(&self, line: &str) -> PyResult<(String, bool)> {
        let log = self.log.as_ref().ok_or_else(|| err("the sweep's runs.jsonl is closed"))?;
        let row: Row = serde_json::from_str(line.trim_end())
            .map_err(|e| err(format!("a worker returned a line that is not a run of a sweep: {e}")))?;
        if self.ids.get(&row.run_id) != Some(&row.index) {
            return Err(err(format!(
                "a worker returned run {} (point {}), which is not in this plan",
                row.run_id, row.index
            )));
        }
        log.append(&row).map_err(err)?;
        let ok = row.ok();
        Ok((row.run_id, ok))
    }

    /// Releases the file and its lock.
    fn close(&mut self) {
        self.log = None;
    }
}

/// Runs one planned point (the JSON of `SweepPlan.todo`) on the configured engine in a pool
/// of `threads` threads (`None`: the global pool) and returns its `runs.jsonl` line; a run
/// that fails gives an error row, only Ctrl-C raises. What a Ray task or an executor runs.
#[pyfunction]
#[pyo3(signature = (point, threads=None))]
pub fn run_point(py: Python<'_>, point: &str, threads: Option<usize>) -> PyResult<String> {
    let planned = Planned::from_json(point).map_err(err)?;
    let pool = Pool::new(threads)?;
    let row = interruptible(py, None, |watch| pool.install(|| sweep::run_point(&planned, watch)))?;
    serde_json::to_string(&row).map_err(err)
}
