//! # promp-rollout
//!
//! Learns Probabilistic Movement Primitives (ProMPs) from demonstrations, learns the
//! system's linearised dynamics from the same data, and executes the ProMP's model-based
//! stochastic controller over large batches of rollouts (Klink 2016, "Model Learning for
//! Probabilistic Movement Primitives"; the math and conventions are in `docs/math.md`).
//!
//! The library is usable without the CLI:
//!
//! ```
//! use promp_rollout::config::{Config, Setting};
//! use promp_rollout::eval::{Engines, RunData, Silent};
//! use promp_rollout::tasks;
//!
//! let mut config = Config::embedded(); // configs/default.toml
//! let settings: Vec<Setting> = ["model.kind=analytic", "rollouts.n=20"].iter().map(|s| s.parse().unwrap()).collect();
//! config.set(&settings).unwrap(); // what `--set` does
//! let (valid, data) = tasks::prepare_run(config, RunData::default()).unwrap();
//! let ev = tasks::batch_eval(&valid, data, Engines::Configured, &Silent).unwrap();
//! println!("dist_error {:?}, diverged {}", ev.main.metrics.dist_error, ev.main.metrics.diverged_fraction);
//! assert!(ev.main.metrics.dist_error.unwrap() > 0.0);
//! ```
//!
//! Module map (the `docs/math.md` section each module implements in parentheses):
//!
//! | module | what it holds |
//! |---|---|
//! | [`config`] | `Config` (TOML, embedded default, `--set` settings, the flags' [`config::aliases`]); `validate()` → [`config::ValidConfig`] |
//! | [`system`] | linear system, planar chain (M(q), bias, presets), RK4 (§1), central-difference linearisation (§9) |
//! | [`demo`] | via-point splines, PD tracking (gains, via-point presets), demonstration CSV |
//! | [`promp`] | basis φ, φ̇, φ̈; ridge fit, μ_w, Σ_w; μ_t, Σ_t (§2) |
//! | [`model`] | `DynamicsModel` trait, `Samples`, analytic / global LR / kd-tree weighted LR (§6), GP inverse dynamics (§10) |
//! | [`control`] | per-time terms (§3); [`control::Controller`], the per-rollout step: law and noise (§4, §5), PD backup (§7), rate clipping (§8) |
//! | [`engine`] | batched rollouts: the CPU engine (generic over f32/f64 and over one rollout or four SIMD lanes per integration: `LaneEngine`, the default), the wgpu GPU engine (f32, `shaders/*.wgsl`, its `ModelPath`s, its pipeline cache on disk); `engine/transition.rs`: divergence, shares, prediction errors and samples, once for both |
//! | [`rng`] | counter-based Philox RNG shared with the shaders (§1); `PhiloxRng` for rand's distributions |
//! | [`metrics`] | `dist_error`, `diverged_fraction`, `pd_share`, `clipped`, prediction errors, `reproduces` (§9); `metrics::null` (the calibrated test), `metrics::corr` (`corr_error`), `metrics::registry` (the one metric table every output iterates) |
//! | [`eval`] | the `batch-eval` pipeline; `eval::cache`, the process's analytic runs |
//! | [`report`] | table, `summary.json`, `rollouts.csv`, SVG figures |
//! | [`files`] | inputs (`-` is stdin) and outputs written all or nothing, through links, never over a device or an input |
//! | [`bench`](mod@bench) | `promp-rollout bench`: throughput and its split; `bench::scaling`, the `--plot` curves |
//! | [`estimate`] | the time of a run before it starts (`sweep`, `reproduce`) |
//! | [`limits`] | memory estimates and caps checked before a command starts |
//! | [`userdata`] | the user's own demonstrations (`--demos-file`) and ProMP (`--promp`) |
//! | [`reproduce`] | `promp-rollout reproduce`: chapter 4's experiments over seeds, both controllers, the report |
//! | [`sweep`] | `promp-rollout sweep`: grid files, `runs.jsonl` (run ids, resume, shards, collect), `results.csv`, `sweep.svg` |
//! | [`tasks`] | the front door: `prepare_run` → `batch_eval` (the one way into a run), `demos`, `fit`, `simulate`, with the CLI's checks |
//! | [`names`] | the spelling of the config's enums (`FromStr`, `Display`; no clap outside the CLI) |
//! | [`scalar`] | the `Real` scalar trait the engines are generic over (f32, f64); `Arith` and `Lanes4`, the number the chain dynamics and RK4 are written in |
//! | [`trig`] | the f64 chain dynamics' own `sin_cos`, one kernel for one lane or four (the scalar and the lane engine give the same bits) |
//! | `cli` | the `promp-rollout` commands, feature `cli` (default; `main.rs` only parses and prints errors) |

pub mod bench;
#[cfg(feature = "cli")]
pub mod cli;
pub mod config;
pub mod control;
pub mod demo;
pub mod engine;
pub mod estimate;
pub mod eval;
pub mod files;
pub mod limits;
pub mod metrics;
pub mod model;
pub mod names;
pub mod promp;
pub mod report;
pub mod reproduce;
pub mod rng;
pub mod scalar;
pub mod sweep;
pub mod system;
pub mod tasks;
pub mod trig;
pub mod userdata;

/// Every error the library reports; `main` prints it on one line and exits with
/// [`Error::exit_code`].
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    #[error(transparent)]
    Demo(#[from] demo::DemoError),
    #[error(transparent)]
    Promp(#[from] promp::PrompError),
    #[error(transparent)]
    Model(#[from] model::ModelError),
    #[error(transparent)]
    Engine(#[from] engine::EngineError),
    #[error(transparent)]
    Report(#[from] report::ReportError),
    #[error(transparent)]
    File(#[from] files::FileError),
    #[error(transparent)]
    Limit(#[from] limits::LimitError),
    #[error(transparent)]
    Simulate(#[from] system::SimulateError),
    #[error(transparent)]
    UserData(#[from] userdata::UserDataError),
    #[error(transparent)]
    Sweep(#[from] sweep::SweepError),
    /// The caller stopped the run ([`eval::Progress::cancelled`]); nothing was written.
    #[error("interrupted")]
    Cancelled,
    /// A sweep or `--collect` that finished, with its outputs written, but without a
    /// successful run for every point: the counts, on one line.
    #[error("{0}")]
    Incomplete(String),
}

impl Error {
    /// The process exit code: 3 for [`Error::Incomplete`] (outputs written, some runs failed
    /// or missing: a scheduler can tell it from a bad input), 141 for a closed stdout (the
    /// shell's code for a SIGPIPE: `| head` ended it), 2 for every other error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Incomplete(_) => 3,
            Error::File(files::FileError::ClosedPipe) => 141,
            _ => 2,
        }
    }
}
