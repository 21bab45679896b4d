//! `promp-rollout sweep`: the arguments and the command ([`crate::sweep`] does the work).

use crate::sweep::{self, Existing, Grid, Plan, Row, Shard, SweepOptions, SweepProgress, show_point};
use crate::{Error, estimate};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

#[derive(Args)]
pub struct SweepArgs {
    /// The grid file (TOML: optional `base`, `[set]`, `[grid]`, `[[zip]]`; docs/sweep.md).
    pub grid: PathBuf,
    /// Output directory: runs.jsonl, results.csv, sweep.svg [default: out/<grid file's name>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Runs at a time, sharing the --threads pool [default: the pool's threads].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run only every N-th point, starting at the I-th (1-based I/N, e.g. a SLURM array's
    /// task of N); merge the shards' directories with --collect.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Continue the sweep in --out: skip the runs its runs.jsonl already holds.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Start the sweep in --out over: empty its runs.jsonl first. With --collect: merge the
    /// collected runs into the runs --out holds, by run id.
    #[arg(long)]
    pub force: bool,
    /// With --resume, run again the points whose last run failed.
    #[arg(long)]
    pub retry_failed: bool,
    /// Expand, resolve and validate every point, print them and the run count, run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Exit 0 when runs failed or (--collect) points are missing; without it such a sweep
    /// exits 3, after writing its outputs.
    #[arg(long)]
    pub allow_failures: bool,
    /// Merge the runs.jsonl of these directories (shards, machines) into --out, then write
    /// results.csv and sweep.svg; runs nothing. Refused where --out holds runs, unless --force.
    #[arg(long, num_args = 1.., value_name = "DIR", conflicts_with_all = ["shard", "resume", "dry_run"])]
    pub collect: Vec<PathBuf>,
}

/// Progress on stderr: indicatif's bar on a terminal, elsewhere a line every 10 s; both say
/// done / failed / total and the time left.
struct Bar {
    bar: ProgressBar,
    state: Mutex<State>,
    plain: bool,
}

struct State {
    started: Instant,
    last: Instant,
    done: usize,
    failed: usize,
    todo: usize,
    skipped: usize,
}

impl Bar {
    fn new() -> Self {
        let now = Instant::now();
        let state = State { started: now, last: now, done: 0, failed: 0, todo: 0, skipped: 0 };
        Self { bar: ProgressBar::new(0), state: Mutex::new(state), plain: !std::io::stderr().is_terminal() }
    }
}

impl SweepProgress for Bar {
    fn start(&self, todo: usize, skipped: usize, total: usize) {
        eprintln!("sweep: {total} runs, {skipped} already in runs.jsonl, {todo} to run");
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        (s.todo, s.skipped) = (todo, skipped);
        self.bar.set_length(todo as u64);
        self.bar.set_style(
            ProgressStyle::with_template("{spinner} runs {bar:40} {pos}/{len} {msg} [{elapsed_precise}, eta {eta}]")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
    }

    fn finished(&self, row: &Row) {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        s.done += 1;
        s.failed += usize::from(!row.ok());
        if s.failed > 0 {
            self.bar.set_message(format!("({} failed)", s.failed));
        }
        self.bar.inc(1);
        if self.plain && (s.last.elapsed() >= Duration::from_secs(10) || s.done == s.todo) {
            s.last = Instant::now();
            let elapsed = s.started.elapsed().as_secs_f64();
            let eta = elapsed / s.done as f64 * (s.todo - s.done) as f64;
            eprintln!(
                "runs {}/{} done, {} failed ({:.0} s, about {:.0} s left)",
                s.done + s.skipped,
                s.todo + s.skipped,
                s.failed,
                elapsed,
                eta
            );
        }
    }
}

fn out_dir(a: &SweepArgs) -> PathBuf {
    a.out.clone().unwrap_or_else(|| {
        let stem = a.grid.file_stem().map_or_else(|| "sweep".into(), |s| s.to_string_lossy().into_owned());
        Path::new("out").join(stem)
    })
}

/// Core-seconds the points should take ([`estimate::core_seconds`]).
fn estimated_core_seconds<'p>(points: impl Iterator<Item = &'p sweep::Planned>) -> f64 {
    points.filter_map(|p| p.config.validate().ok()).map(|v| estimate::core_seconds(&v)).sum()
}

pub fn sweep(a: SweepArgs) -> Result<(), Error> {
    let grid = Grid::from_file(&a.grid)?;
    let plan = Plan::new(grid, None)?;
    let dir = out_dir(&a);
    let jobs = a.jobs.unwrap_or_else(rayon::current_num_threads);
    if jobs == 0 {
        return Err(super::commands::usage("--jobs", "must be at least 1"));
    }
    let mib = plan.run_bytes / 1048576.0;
    if a.dry_run {
        for p in &plan.points {
            let mine = a.shard.is_none_or(|s| s.contains(p.index));
            outln!("{:>6} {} {}{}", p.index, p.run_id, show_point(&p.point), if mine { "" } else { " (other shard)" })?;
        }
        let shard = a.shard.map_or(String::new(), |s| {
            let n = plan.points.iter().filter(|p| s.contains(p.index)).count();
            format!(", {n} in shard {}/{}", s.index, s.count)
        });
        let mine = plan.points.iter().filter(|p| a.shard.is_none_or(|s| s.contains(p.index)));
        outln!(
            "{} runs{shard}; each needs up to about {mib:.0} MiB, {jobs} at a time; about {} in all on {} threads \
             (a rough estimate: docs/sweep.md, Estimates)",
            plan.points.len(),
            estimate::human(estimated_core_seconds(mine) / rayon::current_num_threads() as f64),
            rayon::current_num_threads()
        )?;
        return Ok(());
    }
    let names = [sweep::RUNS_FILE, sweep::results::RESULTS_CSV, sweep::results::SWEEP_SVG];
    crate::files::check_output_dir(&dir, &names)?;
    let inputs: Vec<&Path> = [Some(a.grid.as_path()), plan.grid.base.as_deref()].into_iter().flatten().collect();
    for name in names {
        crate::files::check_not_an_input(&dir.join(name), &inputs, "--out")?;
    }
    if !a.collect.is_empty() {
        let c = sweep::collect(&plan, &a.collect, &dir, a.force)?;
        outln!(
            "collected {} of {} runs ({} failed, {} missing) from {} directories into {}",
            c.found,
            plan.points.len(),
            c.failed,
            c.missing,
            a.collect.len(),
            dir.display()
        )?;
        return incomplete(a.allow_failures, c.failed, c.missing, plan.points.len());
    }
    let existing = match (a.resume, a.force) {
        (true, _) => Existing::Resume,
        (_, true) => Existing::Restart,
        _ => Existing::Refuse,
    };
    if a.retry_failed && !a.resume {
        return Err(super::commands::usage("--retry-failed", "only applies with --resume"));
    }
    let options = SweepOptions { jobs, shard: a.shard, existing, retry_failed: a.retry_failed };
    let (todo, _) = sweep::todo(&plan, &dir, &options)?;
    let threads = rayon::current_num_threads();
    eprintln!(
        "sweep: {} runs to do, about {} on {threads} threads (a rough estimate: docs/sweep.md, Estimates)",
        todo.len(),
        estimate::human(estimated_core_seconds(todo.iter().copied()) / threads as f64)
    );
    let bar = Bar::new();
    if bar.plain {
        bar.bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let started = Instant::now();
    let outcome = sweep::run(&plan, &dir, &options, &bar)?;
    bar.bar.finish_and_clear();
    let shard = a.shard.map_or(String::new(), |s| format!(" (shard {}/{})", s.index, s.count));
    outln!(
        "sweep{shard}: {} runs, {} run now ({} failed), {} already done; {:.1} s; wrote {}",
        outcome.total,
        outcome.ran,
        outcome.failed,
        outcome.skipped,
        started.elapsed().as_secs_f64(),
        names.map(|n| dir.join(n).display().to_string()).join(", ")
    )?;
    if outcome.failed > 0 {
        eprintln!("their errors are in results.csv (--resume --retry-failed runs them again)");
    }
    // Failed rows of earlier calls count too: the exit code is the directory's state.
    let (rows, _) = sweep::runs::read(&dir)?;
    let latest = sweep::latest(rows);
    let mine: Vec<_> = plan.points.iter().filter(|p| a.shard.is_none_or(|s| s.contains(p.index))).collect();
    let failed = mine.iter().filter(|p| latest.get(&p.run_id).is_some_and(|r| !r.ok())).count();
    let missing = mine.iter().filter(|p| !latest.contains_key(&p.run_id)).count();
    incomplete(a.allow_failures, failed, missing, mine.len())
}

/// [`Error::Incomplete`] (exit code 3) when some of the `total` points failed or are missing,
/// unless `allow` (`--allow-failures`) asks for success.
fn incomplete(allow: bool, failed: usize, missing: usize, total: usize) -> Result<(), Error> {
    if failed + missing == 0 {
        return Ok(());
    }
    let what = format!("{failed} of {total} runs failed, {missing} missing");
    if allow {
        eprintln!("warning: {what} (--allow-failures: exit code 0)");
        return Ok(());
    }
    Err(Error::Incomplete(format!("{what}; the outputs are written (exit code 3; --allow-failures exits 0)")))
}
