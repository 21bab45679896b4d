//! `promp-rollout` command line (DESIGN §6): parse, load the config, call the library, print.

use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use promp_rollout::Error;
use promp_rollout::config::{Backend, Config, ModelKind, SystemKind};
use promp_rollout::control::LawKind;
use promp_rollout::control::TimeTerms;
use promp_rollout::demo::Demonstrations;
use promp_rollout::eval::{self, Progress};
use promp_rollout::promp::{Basis, Promp};
use promp_rollout::report::write_atomic;
use promp_rollout::system::rk4;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "promp-rollout",
    version,
    about = "Execute Probabilistic Movement Primitives with learned dynamics, in batches"
)]
struct Cli {
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Learn a ProMP and a dynamics model from demonstrations, execute it in a batch of
    /// rollouts and report how well the rollouts reproduce the learned distribution.
    BatchEval(BatchEvalArgs),
    /// Simulate a system under constant torques; prints CSV `t,q1,dq1,…`.
    Simulate(SimulateArgs),
    /// Generate demonstrations and write them as CSV.
    Demos(DemosArgs),
    /// Fit a ProMP to demonstrations from a CSV file and write it as JSON.
    Fit(FitArgs),
    /// Measure rollout throughput and where the time goes.
    Bench(BenchArgs),
}

#[derive(Clone, Copy, ValueEnum)]
enum BenchBackend {
    Cpu,
    Gpu,
    Both,
}

#[derive(Clone, Copy, ValueEnum)]
enum OnOff {
    On,
    Off,
}

#[derive(Args)]
struct BenchArgs {
    #[arg(long, value_enum, default_value = "quad-pendulum")]
    system: SystemKind,
    /// Batch sizes, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [200usize, 2000, 20000])]
    rollouts: Vec<usize>,
    #[arg(long, value_enum, default_value = "cpu")]
    backend: BenchBackend,
    #[arg(long, value_enum, default_value = "analytic")]
    model: ModelKind,
    /// `off`: open-loop torques instead of the controller (the integration alone).
    #[arg(long, value_enum, default_value = "on")]
    controller: OnOff,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct BatchEvalArgs {
    /// TOML config merged onto the embedded default (configs/default.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The system to execute the ProMP on (a preset; other chains via --config).
    #[arg(long, value_enum)]
    system: Option<SystemKind>,
    /// Number of demonstrations.
    #[arg(long)]
    demos: Option<usize>,
    /// Number of rollouts.
    #[arg(long)]
    rollouts: Option<usize>,
    /// Dynamics model: analytic, global linear regression, or kd-tree weighted linear regression.
    #[arg(long, value_enum)]
    model: Option<ModelKind>,
    /// Model-based law: the thesis' continuous-time law, or the discrete-time midpoint law.
    #[arg(long, value_enum)]
    law: Option<LawKind>,
    /// PD backup controller on (thesis §3.1.4).
    #[arg(long, overrides_with = "no_pd")]
    pd: bool,
    /// PD backup controller off.
    #[arg(long)]
    no_pd: bool,
    /// Rate clipping of the model-based signal on (thesis §3.1.4).
    #[arg(long, overrides_with = "no_clip")]
    clip: bool,
    /// Rate clipping off.
    #[arg(long)]
    no_clip: bool,
    /// Add each batch's observations to the learned model before the next batch.
    #[arg(long)]
    online: bool,
    /// Rollouts per online batch.
    #[arg(long)]
    online_batch: Option<usize>,
    /// Rollout engine.
    #[arg(long, value_enum)]
    backend: Option<Backend>,
    /// Seed of every random draw (demonstrations, initial states, motor noise).
    #[arg(long)]
    seed: Option<u64>,
    /// Output directory (summary.json, rollouts.csv, distribution.svg).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print exactly one JSON object (the summary) on stdout instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct SimulateArgs {
    #[arg(long, value_enum)]
    system: SystemKind,
    /// Initial state q1,dq1,…,qD,dqD (rad, rad/s).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    state: Vec<f64>,
    /// Constant torques u1,…,uD (N·m).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    torque: Vec<f64>,
    #[arg(long)]
    steps: usize,
    /// Step in s (default: the config's dt).
    #[arg(long)]
    dt: Option<f64>,
    /// RK4 substeps per step (default: the config's).
    #[arg(long)]
    substeps: Option<usize>,
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(Args)]
struct DemosArgs {
    #[arg(long, value_enum)]
    system: Option<SystemKind>,
    #[arg(long)]
    n: usize,
    #[arg(long)]
    seed: Option<u64>,
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(Args)]
struct FitArgs {
    /// Demonstration CSV (`demo,t,q1,dq1,…,u1,…`).
    #[arg(long)]
    demos: PathBuf,
    /// Number of basis functions M.
    #[arg(long)]
    basis: Option<usize>,
    /// Basis width h (s²).
    #[arg(long)]
    width: Option<f64>,
    /// Ridge λ.
    #[arg(long)]
    ridge: Option<f64>,
    /// Observation noise σ_y.
    #[arg(long)]
    obs_noise: Option<f64>,
    #[arg(long)]
    out: PathBuf,
}

fn load(path: &Option<PathBuf>) -> Result<Config, Error> {
    Ok(match path {
        Some(p) => Config::from_file(p)?,
        None => Config::embedded(),
    })
}

fn usage(key: &'static str, reason: &str) -> Error {
    Error::Config(promp_rollout::config::ConfigError::Invalid { key, reason: reason.to_string() })
}

/// Progress bar on stderr; indicatif hides it when stderr is not a terminal.
struct Bar(ProgressBar);

impl Progress for Bar {
    fn start(&self, total: u64) {
        self.0.set_length(total);
        self.0.set_style(
            ProgressStyle::with_template("{spinner} rollouts {bar:40} {pos}/{len} [{elapsed_precise}, eta {eta}]")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
    }
    fn inc(&self, n: u64) {
        self.0.inc(n);
    }
}

fn batch_eval(a: BatchEvalArgs) -> Result<(), Error> {
    let mut c = load(&a.config)?;
    if let Some(s) = a.system {
        c.system.kind = s;
        c.system.links = None;
    }
    if let Some(n) = a.demos {
        c.demos.n = n;
    }
    if let Some(n) = a.rollouts {
        c.rollouts.n = n;
    }
    if let Some(m) = a.model {
        c.model.kind = m;
    }
    if let Some(l) = a.law {
        c.control.law = l;
    }
    if a.pd {
        c.control.pd = true;
    }
    if a.no_pd {
        c.control.pd = false;
    }
    if a.clip {
        c.control.clip = true;
    }
    if a.no_clip {
        c.control.clip = false;
    }
    if a.online {
        c.rollouts.online = true;
    }
    if let Some(b) = a.online_batch {
        c.rollouts.online_batch = b;
    }
    if let Some(b) = a.backend {
        c.rollouts.backend = b;
    }
    if let Some(s) = a.seed {
        c.seed = s;
    }
    if let Some(o) = &a.out {
        c.output.dir = o.display().to_string();
    }
    let bar = Bar(ProgressBar::new(0));
    let ev = eval::batch_eval(&c, &bar)?;
    bar.0.finish_and_clear();
    let written = ev.write_outputs(std::path::Path::new(&c.output.dir))?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&ev.summary())
                .map_err(|e| promp_rollout::report::ReportError::Json(e.to_string()))?
        );
    } else {
        print!("{}", ev.table());
        let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
        println!("wrote {}", names.join(", "));
    }
    Ok(())
}

fn simulate(a: SimulateArgs) -> Result<(), Error> {
    let mut c = load(&a.config)?;
    c.system.kind = a.system;
    c.system.links = None;
    if let Some(dt) = a.dt {
        c.time.dt = dt;
        c.time.duration = c.time.duration.max(dt);
    }
    if let Some(s) = a.substeps {
        c.time.substeps = s;
    }
    let valid = c.validate()?;
    let sys = valid.system();
    let (n, d) = (sys.state_dim(), sys.dof());
    if a.state.len() != n {
        return Err(usage("--state", &format!("{} needs {n} values q1,dq1,…", c.system.kind.name())));
    }
    if a.torque.len() != d {
        return Err(usage("--torque", &format!("{} needs {d} values", c.system.kind.name())));
    }
    if a.state.iter().chain(&a.torque).any(|v| !v.is_finite()) {
        return Err(usage("--state/--torque", "values must be finite"));
    }
    if a.steps == 0 {
        return Err(usage("--steps", "must be at least 1"));
    }
    let mut out = String::from("t");
    for i in 1..=d {
        out.push_str(&format!(",q{i},dq{i}"));
    }
    out.push('\n');
    let mut y = a.state.clone();
    for k in 0..=a.steps {
        out.push_str(&(k as f64 * c.time.dt).to_string());
        for v in &y {
            out.push_str(&format!(",{v}"));
        }
        out.push('\n');
        if k < a.steps {
            rk4(sys, &mut y, &a.torque, c.time.dt, c.time.substeps);
        }
    }
    print!("{out}");
    Ok(())
}

fn demos(a: DemosArgs) -> Result<(), Error> {
    let mut c = load(&a.config)?;
    if let Some(s) = a.system {
        c.system.kind = s;
        c.system.links = None;
    }
    c.demos.n = a.n;
    if let Some(s) = a.seed {
        c.seed = s;
    }
    let demos = eval::generate_demos(&c.validate()?);
    write_atomic(&a.out, demos.to_csv().as_bytes())?;
    eprintln!("wrote {} demonstrations of {} to {}", a.n, c.system.kind.name(), a.out.display());
    Ok(())
}

fn fit(a: FitArgs) -> Result<(), Error> {
    let mut c = Config::embedded();
    if let Some(m) = a.basis {
        c.promp.basis = m;
    }
    if let Some(h) = a.width {
        c.promp.width = h;
    }
    if let Some(l) = a.ridge {
        c.promp.ridge = l;
    }
    if let Some(s) = a.obs_noise {
        c.promp.obs_noise = s;
    }
    c.validate()?;
    let demos = Demonstrations::read_csv(&a.demos)?;
    let duration = demos.times[demos.times.len() - 1];
    let trajs: Vec<Vec<Vec<f64>>> =
        (0..demos.demos.len()).map(|j| (0..demos.dof).map(|i| demos.positions(j, i)).collect()).collect();
    let promp = Promp::fit(
        &trajs,
        &demos.times,
        Basis::uniform(c.promp.basis, c.promp.width, duration),
        c.promp.ridge,
        c.promp.obs_noise,
    )?;
    let json = serde_json::to_string_pretty(&promp.to_json(&demos.times, c.promp.ridge))
        .map_err(|e| promp_rollout::report::ReportError::Json(e.to_string()))?;
    write_atomic(&a.out, json.as_bytes())?;
    eprintln!(
        "fitted a ProMP ({} joints, {} demos, M = {}) to {}",
        demos.dof,
        demos.demos.len(),
        c.promp.basis,
        a.out.display()
    );
    Ok(())
}

fn bench(a: BenchArgs) -> Result<(), Error> {
    if a.rollouts.contains(&0) {
        return Err(usage("--rollouts", "batch sizes must be at least 1"));
    }
    let opts = promp_rollout::bench::BenchOptions {
        system: a.system,
        model: a.model,
        rollouts: a.rollouts,
        controller: matches!(a.controller, OnOff::On),
        seed: a.seed,
    };
    let cpu = |t: &TimeTerms<f64>| eval::configured_engine(Backend::Cpu, t);
    let gpu = |t: &TimeTerms<f64>| eval::configured_engine(Backend::Gpu, t);
    let mut rows = Vec::new();
    if matches!(a.backend, BenchBackend::Cpu | BenchBackend::Both) {
        rows.extend(promp_rollout::bench::run(&opts, "cpu-f64", &cpu)?);
    }
    if matches!(a.backend, BenchBackend::Gpu | BenchBackend::Both) {
        rows.extend(promp_rollout::bench::run(&opts, "gpu-f32", &gpu)?);
    }
    let report = promp_rollout::bench::BenchReport { threads: rayon::current_num_threads(), rows };
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&report).map_err(|e| promp_rollout::report::ReportError::Json(e.to_string()))?
        );
    } else {
        println!(
            "promp-rollout bench: {} | model {} | controller {} | {} threads",
            opts.system.name(),
            opts.model.name(),
            if opts.controller { "on" } else { "off" },
            report.threads
        );
        print!("{}", report.table());
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(t) = cli.threads
        && (t == 0 || rayon::ThreadPoolBuilder::new().num_threads(t).build_global().is_err())
    {
        eprintln!("error: --threads must be at least 1");
        return ExitCode::from(2);
    }
    let result = match cli.command {
        Command::BatchEval(a) => batch_eval(a),
        Command::Simulate(a) => simulate(a),
        Command::Demos(a) => demos(a),
        Command::Fit(a) => fit(a),
        Command::Bench(a) => bench(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
