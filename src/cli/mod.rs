//! The `promp-rollout` command line (README, Command line): argument definitions here, the
//! commands in [`commands`]. `main.rs` parses, calls [`run`] and prints an error on one line.

/// `print!` to stdout through [`crate::files::write_stdout`]: a closed pipe or a full disk is
/// an error the command returns, never a panic.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::files::write_stdout(&format!($($arg)*))
    };
}

/// [`out!`] with a newline.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::files::write_stdout(&(format!($($arg)*) + "\n"))
    };
}

pub mod aliases;
pub mod commands;
pub mod sweep;
#[cfg(test)]
mod tests;

use crate::config::ModelKind;
use aliases::{AliasSet, Aliases, BenchFlags, RunFlags, SystemFlags, SystemSeedFlags};
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser)]
/// The parsed command line.
#[command(
    name = "promp-rollout",
    version,
    about = "Execute Probabilistic Movement Primitives with learned dynamics, in batches",
    allow_negative_numbers = true
)]
pub struct Cli {
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand)]
pub enum Command {
    /// Learn a ProMP and a dynamics model from demonstrations, execute it in a batch of
    /// rollouts and report how well the rollouts reproduce the learned distribution.
    #[command(allow_negative_numbers = true)]
    BatchEval(BatchEvalArgs),
    /// Simulate a system under constant torques; prints CSV `t,q1,dq1,…`.
    #[command(allow_negative_numbers = true)]
    Simulate(SimulateArgs),
    /// Generate demonstrations and write them as CSV.
    #[command(allow_negative_numbers = true)]
    Demos(DemosArgs),
    /// Fit a ProMP to demonstrations from a CSV file and write it as JSON.
    #[command(allow_negative_numbers = true)]
    Fit(FitArgs),
    /// Measure rollout throughput and where the time goes.
    #[command(allow_negative_numbers = true)]
    Bench(BenchArgs),
    /// Run every experiment of the thesis' chapter 4 (figures 4.1–4.10, 5.1) over seeds,
    /// under the thesis' and the project's controller; writes report.md, report.json and
    /// one SVG per figure.
    #[command(allow_negative_numbers = true)]
    Reproduce(ReproduceArgs),
    /// Run many batch-evals from a grid file of dotted settings (docs/sweep.md): runs.jsonl
    /// (one line per run, resumable), results.csv and sweep.svg.
    #[command(allow_negative_numbers = true)]
    Sweep(sweep::SweepArgs),
}

#[derive(Clone, Copy, ValueEnum)]
pub enum BenchBackend {
    Cpu,
    CpuScalar,
    Gpu,
    Both,
    All,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

/// The configuration of a command: a TOML file, dotted-key settings and the command's
/// ergonomic flags (aliases of config keys, `S`), merged in that order onto the embedded
/// default (configs/default.toml).
#[derive(Args)]
pub struct ConfigArgs<S: AliasSet + Send + Sync + 'static> {
    /// TOML config merged onto the embedded default (configs/default.toml); `-`: stdin.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Set one key of the TOML after --config, e.g. `--set control.pd_gain_scale=1.0` or
    /// `--set demos.torque_noise=0` (repeatable; the flags below override both).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    #[command(flatten)]
    pub aliases: Aliases<S>,
}

#[derive(Args)]
pub struct BenchArgs {
    #[command(flatten)]
    pub cfg: ConfigArgs<BenchFlags>,
    /// Batch sizes to time, comma-separated (bench's own option, not `rollouts.n`)
    /// [default: 200,2000,20000].
    #[arg(long, value_delimiter = ',', default_values_t = [200usize, 2000, 20000], hide_default_value = true)]
    pub rollouts: Vec<usize>,
    /// Engines to time: cpu (f64, four rollouts per SIMD integration, rayon), cpu-scalar (f64,
    /// one rollout at a time: the same numbers), gpu (wgpu, f32; an error without an adapter),
    /// both (cpu and gpu) or all three; or a comma-separated list of them.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "cpu")]
    pub backend: Vec<BenchBackend>,
    /// Dynamics model the controller queries: analytic, linear, weighted or gp (bench's own
    /// option, not `model.kind`: the learned ones are fitted to the config's demonstrations).
    #[arg(long, default_value = "analytic")]
    pub model: ModelKind,
    /// `off`: open-loop torques instead of the controller (the integration alone).
    #[arg(long, value_enum, default_value = "on")]
    pub controller: OnOff,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Measure the scaling curves instead of the table: rollout-steps/s against rollouts (the
    /// --rollouts list), links (1, 2, 4, 8) and stored samples (weighted model), one line per
    /// engine of --backend; writes rollouts.svg, links.svg, samples.svg and scaling.json to DIR.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<std::path::PathBuf>,
    /// With --plot: a rate measured elsewhere drawn on the rollouts figure, as
    /// LABEL:ROLLOUTS:RATE, e.g. `mujoco:2000:31700` (benches/compare_mujoco.py's output).
    #[arg(long, value_name = "LABEL:ROLLOUTS:RATE", requires = "plot")]
    pub reference: Option<String>,
}

#[derive(Args)]
pub struct BatchEvalArgs {
    #[command(flatten)]
    pub cfg: ConfigArgs<RunFlags>,
    /// Print exactly one JSON object (the summary) on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct SimulateArgs {
    /// Initial state q1,dq1,…,qD,dqD (rad, rad/s).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, required = true)]
    pub state: Vec<f64>,
    /// Constant torques u1,…,uD (N·m).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, required = true)]
    pub torque: Vec<f64>,
    /// Number of steps of --dt (at most 10⁶); prints steps + 1 rows, t = 0 included.
    #[arg(long)]
    pub steps: usize,
    /// Step in s (default: the config's dt).
    #[arg(long)]
    pub dt: Option<f64>,
    /// RK4 substeps per step (default: the config's).
    #[arg(long)]
    pub substeps: Option<usize>,
    /// The system (`--system`, or `[system]` of --config: a chain with `kind = "chain"` and
    /// `links` included), `time.dt` and `time.substeps`.
    #[command(flatten)]
    pub cfg: ConfigArgs<SystemFlags>,
}

#[derive(Args)]
pub struct DemosArgs {
    /// Number of demonstrations.
    #[arg(long)]
    pub n: usize,
    /// Output CSV (`demo,t,q1,dq1,…,u1,…`), written only when complete; `-`: stdout.
    #[arg(long)]
    pub out: PathBuf,
    /// System, time grid, via-points, gains, torque noise, seed.
    #[command(flatten)]
    pub cfg: ConfigArgs<SystemSeedFlags>,
}

#[derive(Args)]
pub struct FitArgs {
    /// Demonstration CSV (`demo,t,q1,dq1,…,u1,…`); `-`: stdin.
    #[arg(long)]
    pub demos: PathBuf,
    /// Number of basis functions M (`promp.basis` of the embedded default).
    #[arg(long, help = aliases::with_default("Number of basis functions M [promp.basis]", "promp.basis"))]
    pub basis: Option<usize>,
    /// Basis width h (s²).
    #[arg(long, help = aliases::with_default("Basis width h, s² [promp.width]", "promp.width"))]
    pub width: Option<f64>,
    /// Ridge λ.
    #[arg(long, help = aliases::with_default("Ridge λ of the fit [promp.ridge]", "promp.ridge"))]
    pub ridge: Option<f64>,
    /// Observation noise σ_y.
    #[arg(long, help = aliases::with_default("Observation noise σ_y, rad [promp.obs_noise]", "promp.obs_noise"))]
    pub obs_noise: Option<f64>,
    /// Output JSON (basis, μ_w, Σ_w, per-step state mean and std), written only when complete;
    /// `-`: stdout.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args)]
pub struct ReproduceArgs {
    /// Seeds per experiment, 1..=N (default 5; --quick: 1). Online experiments run
    /// max(N, 10) demonstration sets (--quick: max(N, 2)).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// The smoke-test scale: 100 rollouts per run, 1 seed, 2 demonstration sets, a cheaper
    /// GP hyperparameter search (on 2 cores 13 s, the full run 15 min: docs/sweep.md, Estimates).
    #[arg(long)]
    pub quick: bool,
    /// Output directory (default out/reproduce).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Set one key of every preset (repeatable), e.g. `--set demos.torque_noise=0` to measure
    /// chapter 4 on noise-free demonstrations.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Run only these experiments, comma-separated (e.g. `fig4.9,controls`).
    #[arg(long, value_delimiter = ',', value_name = "ID,..")]
    pub only: Vec<String>,
    /// Continue the chapter in --out: take the runs its runs.jsonl holds (each (preset,
    /// seed) is appended there as it finishes), run the rest.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Start over: empty --out's runs.jsonl first.
    #[arg(long)]
    pub force: bool,
    /// Run only every N-th (preset, seed) pair, from the I-th (1-based I/N), into --out's
    /// runs.jsonl, and no report; then `reproduce --collect` the shards' directories.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<crate::sweep::Shard>,
    /// Write the report of the runs in these directories' runs.jsonl (shards, machines,
    /// with the same --seeds/--quick/--set/--only); runs nothing.
    #[arg(long, num_args = 1.., value_name = "DIR", conflicts_with_all = ["shard", "resume", "force"])]
    pub collect: Vec<PathBuf>,
}

/// Runs one parsed command.
pub fn run(cli: Cli) -> Result<(), crate::Error> {
    match cli.command {
        Command::BatchEval(a) => commands::batch_eval(a),
        Command::Simulate(a) => commands::simulate(a),
        Command::Demos(a) => commands::demos(a),
        Command::Fit(a) => commands::fit(a),
        Command::Bench(a) => commands::bench(a),
        Command::Reproduce(a) => commands::reproduce(a),
        Command::Sweep(a) => sweep::sweep(a),
    }
}

/// The worker threads to use for `--threads requested` ([`crate::limits::worker_threads`]);
/// zero is an error.
pub fn threads(requested: usize) -> Result<(usize, Option<String>), crate::Error> {
    if requested == 0 {
        return Err(commands::usage("--threads", "must be at least 1"));
    }
    Ok(crate::limits::worker_threads(requested, "--threads"))
}
