//! The analytic runs of one process, kept by everything they depend on, so that the
//! reference (and the baseline, its twin under the discrete law) of a (system, ProMP, seed,
//! rollouts, time grid, controller) is computed once per process however many runs ask for
//! it: the points of a sweep over model settings or gains, the two controllers of a
//! `reproduce` pair, repeated calls from Python.
//!
//! A key is the SHA-256 of the `Debug` text of the run's inputs (`Debug` prints every f64
//! exactly), so two runs share an entry only when every input is equal to the bit. The engine
//! is part of the key, and only the CPU engines are cached (the GPU engine's variants share
//! one name). Served runs
//! are the same numbers as a new run (the engines are deterministic), with no time of their
//! own (`wall_seconds` 0).

use super::Run;
use sha2::{Digest, Sha256};
use std::sync::Mutex;

/// Entries kept (oldest evicted first): a run holds its moments and at most its recorded
/// rollouts, a few MB.
const ENTRIES: usize = 16;

/// A run's identity: the hash of its inputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Key([u8; 32]);

impl Key {
    /// The key of a run whose inputs, all of them, `inputs` prints.
    pub fn of(inputs: &dyn std::fmt::Debug) -> Self {
        Self(Sha256::digest(format!("{inputs:?}").as_bytes()).into())
    }
}

static RUNS: Mutex<Vec<(Key, Run)>> = Mutex::new(Vec::new());

/// The run stored under `key` if it recorded at least `record` rollouts, with its first
/// `record` trajectories and no time of its own.
pub fn get(key: Key, record: usize) -> Option<Run> {
    let runs = RUNS.lock().unwrap_or_else(|e| e.into_inner());
    // A run records at most its rollouts.
    let wanted = |r: &Run| record.min(r.metrics.rollouts as usize);
    let (_, run) = runs.iter().find(|(k, r)| *k == key && r.trajectories.len() >= wanted(r))?;
    Some(Run { trajectories: run.trajectories[..wanted(run)].to_vec(), wall_seconds: 0.0, ..run.clone() })
}

/// Keeps `run` under `key` (replacing an entry of the same key with fewer recorded rollouts).
pub fn put(key: Key, run: &Run) {
    let mut runs = RUNS.lock().unwrap_or_else(|e| e.into_inner());
    runs.retain(|(k, _)| *k != key);
    if runs.len() == ENTRIES {
        runs.remove(0);
    }
    runs.push((key, run.clone()));
}
