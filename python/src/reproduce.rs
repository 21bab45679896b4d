//! The native half of `python -m promp_rollout reproduce` (python/promp_rollout/_reproduce.py
//! drives the backends): the chapter's (preset, seed) pairs, one pair's run for a remote
//! worker, the checkpoint file the driver appends the workers' lines to, and the report of
//! the lines, as `promp-rollout reproduce [--collect]` writes it.

use crate::err;
use crate::interrupt::{Pool, interruptible};
use promp_rollout::reproduce::{self, Checkpoints, Options, Part, checkpoint::CHECKPOINTS};
use promp_rollout::sweep::RunLog;
use pyo3::prelude::*;
use std::path::PathBuf;

/// The options of `reproduce [--quick] [--seeds N] [--set K=V]... [--only ID,..]` as JSON
/// (what the other functions take), checked.
#[pyfunction]
#[pyo3(signature = (quick=false, seeds=None, set=Vec::new(), only=Vec::new()))]
pub fn reproduce_options(quick: bool, seeds: Option<u64>, set: Vec<String>, only: Vec<String>) -> PyResult<String> {
    let mut options = Options::scaled(quick, seeds).map_err(err)?;
    (options.set, options.only) = (set, only);
    options.check().map_err(err)?;
    serde_json::to_string(&options).map_err(err)
}

fn options(json: &str) -> PyResult<Options> {
    serde_json::from_str(json).map_err(|e| err(format!("not reproduce options: {e}")))
}

/// One pair as Python sees it: `(index, key, experiment, preset, seed)`.
type Pair = (usize, String, String, String, u64);

/// Every pair of the chapter, in the order `--shard` splits.
#[pyfunction]
pub fn reproduce_pairs(options_json: &str) -> PyResult<Vec<Pair>> {
    let pairs = reproduce::pairs(&options(options_json)?).map_err(err)?;
    Ok(pairs.into_iter().map(|p| (p.index, p.key, p.experiment.into(), p.preset.into(), p.seed)).collect())
}

/// The keys of the pairs `out/runs.jsonl` holds (none when it does not exist).
#[pyfunction]
pub fn reproduce_done(out: PathBuf) -> PyResult<Vec<String>> {
    let (rows, _) =
        promp_rollout::sweep::runs::read_lines::<reproduce::PairRow>(&out.join(CHECKPOINTS)).map_err(err)?;
    Ok(rows.into_iter().map(|r| r.key).collect())
}

/// Runs pair `index` (both controllers) in a pool of `threads` threads (`None`: the global
/// pool) and returns its checkpoint line; what a Ray task runs. Ctrl-C raises
/// KeyboardInterrupt between batches.
#[pyfunction]
#[pyo3(signature = (options_json, index, threads=None))]
pub fn reproduce_run_pair(
    py: Python<'_>,
    options_json: &str,
    index: usize,
    threads: Option<usize>,
) -> PyResult<String> {
    let options = options(options_json)?;
    let pool = Pool::new(threads)?;
    interruptible(py, None, |watch| pool.install(|| reproduce::run_pair(&options, index, watch)))
}

/// `out/runs.jsonl` open for appending pairs' lines (locked: one writer).
#[pyclass(module = "promp_rollout._native", name = "ReproduceLog")]
pub struct ReproduceLog {
    log: Option<RunLog>,
}

#[pymethods]
impl ReproduceLog {
    /// Opens `out/runs.jsonl`; `restart` empties it first.
    #[new]
    fn new(out: PathBuf, restart: bool) -> PyResult<Self> {
        promp_rollout::files::check_output_dir(&out, &[CHECKPOINTS]).map_err(err)?;
        Ok(Self { log: Some(RunLog::open_file(&out.join(CHECKPOINTS), restart).map_err(err)?) })
    }

    /// Appends one pair's line (as `reproduce_run_pair` returned it), flushed to disk.
    fn append(&self, line: &str) -> PyResult<()> {
        if serde_json::from_str::<reproduce::PairRow>(line).is_err() || !line.ends_with('\n') {
            return Err(err("not one line of reproduce_run_pair"));
        }
        let log = self.log.as_ref().ok_or_else(|| err("the log is closed"))?;
        log.append_line(line).map_err(err)
    }

    fn close(&mut self) {
        self.log = None;
    }
}

/// The report of the chapter: with `collect`, of the pairs in those directories (running
/// nothing, `reproduce --collect`); without, the whole chapter run here (`reproduce`,
/// resuming from `out/runs.jsonl` when `resume`, else starting it over). Writes report.md,
/// report.json and the SVGs into `out`; returns (the summary table's lines, the files
/// written, the wall seconds). `progress`: a line per pair on stderr.
#[pyfunction]
#[pyo3(signature = (options_json, out, resume=true, collect=Vec::new(), progress=true, earlier_seconds=0.0))]
pub fn reproduce_report(
    py: Python<'_>,
    options_json: &str,
    out: PathBuf,
    resume: bool,
    collect: Vec<PathBuf>,
    progress: bool,
    earlier_seconds: f64,
) -> PyResult<(Vec<String>, Vec<PathBuf>, f64)> {
    let options = options(options_json)?;
    promp_rollout::files::check_output_dir(&out, &[CHECKPOINTS]).map_err(err)?;
    let (checkpoints, part) = if collect.is_empty() {
        (Checkpoints::default().open(&out, resume, !resume).map_err(err)?, Part::All)
    } else {
        (Checkpoints::read(&collect).map_err(err)?, Part::Collected)
    };
    // One line per pair on stderr, as the CLI prints them.
    let log = |line: &str| {
        if progress {
            eprintln!("{line}");
        }
    };
    // The report holds `Rc`s: it is written and summarised on the worker thread.
    interruptible(py, None, |watch| {
        let Some(mut report) = reproduce::reproduce_part(&options, checkpoints, part, &log, watch)? else {
            return Err(promp_rollout::tasks::usage("--collect", "no report of a part of the chapter"));
        };
        // The pairs the caller ran on Ray or an executor before: part of the command's time.
        report.wall_seconds += earlier_seconds.max(0.0);
        let written = report.write(&out)?;
        let table = report
            .experiments
            .iter()
            .map(|e| format!("| {} | {} | {} | {} |", e.experiment.id, e.matches.word(), e.matches_best.word(), e.why))
            .collect();
        Ok((table, written, report.wall_seconds))
    })
}
