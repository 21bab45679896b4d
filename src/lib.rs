//! # promp-rollout
//!
//! Learns Probabilistic Movement Primitives (ProMPs) from demonstrations, learns the
//! system's linearised dynamics from the same data, and executes the ProMP's model-based
//! stochastic controller over large batches of rollouts (Klink 2016, "Model Learning for
//! Probabilistic Movement Primitives"; the contract is `DESIGN.md`).
//!
//! The library is usable without the CLI:
//!
//! ```
//! use promp_rollout::config::{Config, ModelKind};
//! use promp_rollout::eval::{batch_eval, Silent};
//!
//! let mut config = Config::embedded(); // configs/default.toml
//! config.model.kind = ModelKind::Analytic;
//! config.rollouts.n = 20;
//! let ev = batch_eval(&config, &Silent).unwrap();
//! println!("dist_error {:?}, diverged {}", ev.main.metrics.dist_error, ev.main.metrics.diverged_fraction);
//! assert!(ev.main.metrics.dist_error.unwrap() > 0.0);
//! ```
//!
//! Module map (DESIGN §2; equations of DESIGN §4 in brackets):
//!
//! | module | what it holds |
//! |---|---|
//! | [`config`] | `Config` (TOML), embedded default, `validate()` |
//! | [`system`] | linear system, planar chain (M(q), bias), RK4, central-difference linearisation |
//! | [`demo`] | via-point splines, PD tracking, demonstration CSV |
//! | [`promp`] | basis φ, φ̇, φ̈ [Basis]; ridge fit, μ_w, Σ_w [Fit]; μ_t, Σ_t |
//! | [`model`] | `DynamicsModel` trait, analytic / global LR / kd-tree weighted LR [Learned models] |
//! | [`control`] | per-time terms [Per-time terms]; per-sample law and noise [Per-sample law]; PD backup; rate clipping |
//! | [`engine`] | batched rollouts: the CPU engine (generic over f32/f64), the wgpu GPU engine (f32, `shaders/*.wgsl`) |
//! | [`rng`] | counter-based Philox RNG shared with the shaders |
//! | [`metrics`] | `dist_error`, `diverged_fraction`, `pd_share`, `clipped`, prediction errors (DESIGN §5) |
//! | [`eval`] | the `batch-eval` pipeline |
//! | [`report`] | table, `summary.json`, `rollouts.csv`, SVG figures |
//! | [`bench`] | `promp-rollout bench`: throughput and its split |

pub mod bench;
pub mod config;
pub mod control;
pub mod demo;
pub mod engine;
pub mod eval;
pub mod metrics;
pub mod model;
pub mod promp;
pub mod report;
pub mod rng;
pub mod scalar;
pub mod system;

/// Every error the library reports; `main` prints it on one line and exits with code 2.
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
}
