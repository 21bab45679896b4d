//! Long calls from Python: the work on a worker thread that Ctrl-C stops, its progress
//! handed to a Python object on the interpreter's thread, and a thread pool of its own.

use crate::err;
use promp_rollout::eval::Progress;
use promp_rollout::sweep::{Row, SweepProgress};
use pyo3::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Rollouts per batch of an interruptible run: a batch of the quad pendulum's default
/// controller takes about 0.3 s on two cores, so Ctrl-C is answered within about that.
const INTERRUPTIBLE_BATCH: usize = 128;

/// What the interpreter's thread and the work share: the stop flag Ctrl-C sets, and the
/// counters the work advances (rollouts of a run, runs of a sweep).
#[derive(Default)]
pub struct Watch {
    stop: AtomicBool,
    done: AtomicU64,
    total: AtomicU64,
    failed: AtomicU64,
}

impl Watch {
    fn counts(&self) -> (u64, u64, u64) {
        (self.done.load(Ordering::Relaxed), self.total.load(Ordering::Relaxed), self.failed.load(Ordering::Relaxed))
    }
}

/// A run's progress: rollouts done of the run's total (main, baseline and reference runs).
impl Progress for Watch {
    fn start(&self, total: u64) {
        self.total.store(total, Ordering::Relaxed);
    }
    fn inc(&self, n: u64) {
        self.done.fetch_add(n, Ordering::Relaxed);
    }
    fn cancelled(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
    fn max_batch(&self) -> Option<usize> {
        Some(INTERRUPTIBLE_BATCH)
    }
}

/// A sweep's progress: runs finished (and failed) of the runs to do.
impl SweepProgress for Watch {
    fn start(&self, todo: usize, _done: usize, _total: usize) {
        self.total.store(todo as u64, Ordering::Relaxed);
    }
    fn finished(&self, row: &Row) {
        self.failed.fetch_add(u64::from(!row.ok()), Ordering::Relaxed);
        self.done.fetch_add(1, Ordering::Relaxed);
    }
    fn cancelled(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
    fn max_batch(&self) -> Option<usize> {
        Some(INTERRUPTIBLE_BATCH)
    }
}

/// Runs `work` on a worker thread while this (the interpreter's) thread checks for signals
/// every 50 ms with the GIL released in between: Ctrl-C stops the work at its next batch and
/// raises KeyboardInterrupt here. A notebook's "interrupt kernel" works the same way. When
/// `progress` is given, its `update(done, total, failed)` is called with the watch's counts
/// whenever they change (an exception it raises stops the work too).
pub fn interruptible<T: Send>(
    py: Python<'_>,
    progress: Option<&Bound<'_, PyAny>>,
    work: impl FnOnce(&Watch) -> Result<T, promp_rollout::Error> + Send,
) -> PyResult<T> {
    let watch = Watch::default();
    std::thread::scope(|s| {
        let shared = &watch;
        let worker = s.spawn(move || work(shared));
        let mut shown = None;
        let mut show = || -> PyResult<()> {
            let counts = watch.counts();
            match progress {
                Some(p) if shown != Some(counts) => {
                    shown = Some(counts);
                    p.call_method1("update", counts).map(drop)
                }
                _ => Ok(()),
            }
        };
        while !worker.is_finished() {
            if let Err(e) = py.check_signals().and_then(|()| show()) {
                watch.stop.store(true, Ordering::Relaxed);
                let _ = py.detach(|| worker.join());
                return Err(e);
            }
            py.detach(|| std::thread::sleep(std::time::Duration::from_millis(50)));
        }
        match worker.join() {
            Ok(result) => {
                let value = result.map_err(err)?;
                show()?;
                Ok(value)
            }
            Err(_) => Err(err("the run panicked (a bug: please report it)")),
        }
    })
}

/// `requested` threads clamped to the cores, the warning on stderr.
fn clamped(requested: usize, source: &str) -> usize {
    let (n, warning) = promp_rollout::limits::worker_threads(requested, source);
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    n
}

/// Sizes rayon's global pool from `RAYON_NUM_THREADS` clamped to the cores, as the CLI does
/// (a pool already built stays as it is).
pub fn clamp_global_pool() {
    if let Some(n) = promp_rollout::limits::rayon_env_threads() {
        let _ = rayon::ThreadPoolBuilder::new().num_threads(clamped(n, "RAYON_NUM_THREADS")).build_global();
    }
}

/// A rayon pool of `threads` threads for one call (`None`: the global pool, sized by
/// `RAYON_NUM_THREADS` or the machine's cores once per process).
pub struct Pool(Option<rayon::ThreadPool>);

impl Pool {
    pub fn new(threads: Option<usize>) -> PyResult<Self> {
        match threads {
            None => Ok(Self(None)),
            Some(0) => Err(err("threads must be at least 1 (or None for the global pool)")),
            Some(n) => rayon::ThreadPoolBuilder::new()
                .num_threads(clamped(n, "threads"))
                .build()
                .map(|p| Self(Some(p)))
                .map_err(|e| err(format!("cannot start {n} threads: {e}"))),
        }
    }

    /// `f` with the pool's threads (rayon's parallel work inside it runs there).
    pub fn install<T: Send>(&self, f: impl FnOnce() -> T + Send) -> T {
        match &self.0 {
            Some(pool) => pool.install(f),
            None => f(),
        }
    }
}
