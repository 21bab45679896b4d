//! Resource limits checked before any work starts: a run whose memory estimate exceeds the
//! memory available is refused with one line instead of growing until the OS kills it.
//!
//! The estimates count the large buffers a command holds at once (8 bytes per `f64`, about
//! 25 bytes per number written as text, 40 bytes of overhead per heap row); they are upper
//! bounds within a small factor, not measurements. The budget is `MemAvailable` of
//! `/proc/meminfo`, or [`FALLBACK_MEMORY`] where the OS does not tell it.

/// The memory budget where `/proc/meminfo` is not readable (8 GiB).
pub const FALLBACK_MEMORY: u64 = 8 << 30;

/// Control steps per rollout, demonstration or `simulate` run (`T` of docs/math.md §1), at most.
pub const MAX_STEPS: usize = 1_000_000;

/// Bytes of one input file (config, grid, demonstrations CSV, ProMP JSON, URDF), at most:
/// 1 GiB, some 8 000 demonstrations of the 7-joint arm as CSV.
pub const MAX_INPUT_BYTES: u64 = 1 << 30;

/// Largest magnitude of a state, torque or ProMP mean the inputs may hold (rad, rad/s, N·m,
/// or the linear system's own units). Beyond it no movement is resolved: the GPU's f32
/// steps by ≥ 0.06 there, and a ProMP's covariance (the values squared, summed over
/// demonstrations) keeps none of a movement's digits; a value past it is an outlier or a
/// unit error, refused with where it is rather than run into a singular covariance or a
/// batch of diverged rollouts.
pub const MAX_MAGNITUDE: f64 = 1e6;

/// RK4 substeps per control step, at most (`time.substeps`, `--substeps`).
pub const MAX_SUBSTEPS: usize = 10_000;

const F64: f64 = 8.0;
const TEXT: f64 = 25.0;
const ROW: f64 = 40.0;

/// The worker threads to start for a request of `requested` made through `source` (`--threads`,
/// `RAYON_NUM_THREADS`, Python's `threads=`): at most the available parallelism (more does
/// not help, results do not depend on it, and 10 000 threads took 75 s to start and stop for
/// a 0.06 s run); the second value is a warning when the request was clamped.
pub fn worker_threads(requested: usize, source: &str) -> (usize, Option<String>) {
    let available = std::thread::available_parallelism().map_or(1, |n| n.get());
    if requested > available {
        let warning =
            format!("warning: {source} {requested} is more than the {available} available cores; using {available}");
        return (available, Some(warning));
    }
    (requested, None)
}

/// `RAYON_NUM_THREADS` where it holds a whole number of at least 1 (otherwise rayon, too,
/// ignores it and uses every core).
pub fn rayon_env_threads() -> Option<usize> {
    std::env::var("RAYON_NUM_THREADS").ok()?.trim().parse().ok().filter(|&n| n > 0)
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LimitError {
    #[error("{what} needs about {need_mib:.0} MiB of memory, more than the {available_mib:.0} MiB available")]
    Memory { what: String, need_mib: f64, available_mib: f64 },
}

/// Bytes of memory available to this process (`MemAvailable`), or [`FALLBACK_MEMORY`].
pub fn available_memory() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            let line = s.lines().find(|l| l.starts_with("MemAvailable:"))?;
            let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            Some(kib * 1024)
        })
        .unwrap_or(FALLBACK_MEMORY)
}

/// Refuses `bytes` (an estimate for `what`) when it exceeds the available memory.
pub fn check_memory(what: impl Into<String>, bytes: f64) -> Result<(), LimitError> {
    let available = available_memory() as f64;
    if bytes.is_finite() && bytes <= available {
        Ok(())
    } else {
        Err(LimitError::Memory { what: what.into(), need_mib: bytes / 1048576.0, available_mib: available / 1048576.0 })
    }
}

/// `n` demonstrations of `steps` steps of a `dof`-joint system, held and (`csv`) written.
pub fn demos_bytes(n: usize, steps: usize, dof: usize, csv: bool) -> f64 {
    let rows = n as f64 * steps as f64;
    let held = rows * (3.0 * dof as f64 * F64 + 2.0 * ROW);
    let text = if csv { rows * (3.0 * dof as f64 + 2.0) * TEXT } else { 0.0 };
    held + text
}

/// A ProMP fit of `m` basis functions over `steps` samples of `dof` joints from `n` demos,
/// with its JSON text (`fit`): `Φ`, the ridge system, the weights, `Σ_w` and its text.
pub fn fit_bytes(m: usize, steps: usize, dof: usize, n: usize) -> f64 {
    let (m, t, d, n) = (m as f64, steps as f64, dof as f64, n as f64);
    let dm = d * m;
    F64 * (t * m + 2.0 * m * m + n * dm + 2.0 * dm * dm) + TEXT * dm * dm + t * 2.0 * d * 2.0 * dm * F64
}

/// Rollout batches of `batch` rollouts with `recorded` trajectories and, online, every
/// rollout's regression samples kept in the model (twice: samples and the kd-tree).
pub fn rollout_bytes(batch: usize, steps: usize, dof: usize, recorded: usize, samples_of: usize) -> f64 {
    let (t, d) = (steps as f64, dof as f64);
    let per_rollout = 64.0 * d * F64 + 4.0 * ROW;
    let traj = recorded as f64 * t * 3.0 * d * F64;
    let samples = 2.0 * samples_of as f64 * (t - 1.0).max(0.0) * 5.0 * d * F64;
    batch as f64 * per_rollout + traj + samples
}

/// `simulate`'s CSV of `steps + 1` rows of a `state`-dimensional state.
pub fn simulate_bytes(steps: usize, state: usize) -> f64 {
    (steps as f64 + 1.0) * (state as f64 + 1.0) * TEXT
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_requests_are_refused_and_small_ones_pass() {
        assert!(check_memory("demos", demos_bytes(5, 301, 2, true)).is_ok());
        let e = check_memory("demos", demos_bytes(100_000_000, 301, 2, true)).unwrap_err();
        assert!(e.to_string().contains("demos needs about"), "{e}");
        assert!(check_memory("fit", fit_bytes(100_000_000, 301, 2, 5)).is_err());
        assert!(check_memory("inf", f64::INFINITY).is_err());
    }
}
