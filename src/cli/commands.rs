//! The commands of `promp-rollout`: each merges its flags onto the config, checks inputs,
//! resources and the output location before any work, runs the library and prints.

use super::aliases::AliasSet;
use super::{
    BatchEvalArgs, BenchArgs, BenchBackend, ConfigArgs, DemosArgs, FitArgs, OnOff, ReproduceArgs, SimulateArgs,
};
use crate::Error;
use crate::config::{Backend, Config, Setting};
use crate::control::TimeTerms;
use crate::demo::Demonstrations;
use crate::eval::{self, Engines, Progress, RunData};
use crate::limits::{self, check_memory};
use crate::report::{ReportError, check_output_dir, check_output_file, write_atomic};
use crate::tasks;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The config of `--config` (or the embedded default) with the `--set`s, then the flags,
/// merged on.
fn load<S: AliasSet + Send + Sync>(a: &ConfigArgs<S>) -> Result<Config, Error> {
    let mut c = match &a.config {
        Some(p) => Config::from_file(p)?,
        None => Config::embedded(),
    };
    let sets = a.set.iter().map(|s| s.parse::<Setting>()).collect::<Result<Vec<_>, _>>()?;
    c.set(&sets)?;
    c.apply_aliases(&a.aliases.given)?;
    // Stdin holds one input: a second reader would see its end.
    let from_stdin: Vec<&str> = [
        (a.config.as_deref().is_some_and(crate::files::is_stdio), "--config"),
        (c.demos.file.as_deref() == Some(crate::files::STDIO), "--demos-file (demos.file)"),
        (c.promp.file.as_deref() == Some(crate::files::STDIO), "--promp (promp.file)"),
    ]
    .into_iter()
    .filter_map(|(is, name)| is.then_some(name))
    .collect();
    if from_stdin.len() > 1 {
        return Err(usage(
            from_stdin[1],
            &format!("stdin is used twice ({}): give all but one a file", from_stdin.join(", ")),
        ));
    }
    Ok(c)
}

pub use crate::tasks::usage;

fn json<T: serde::Serialize>(v: &T, pretty: bool) -> Result<String, Error> {
    let text = if pretty { serde_json::to_string_pretty(v) } else { serde_json::to_string(v) };
    Ok(text.map_err(|e| ReportError::Json(e.to_string()))?)
}

/// Progress on stderr: indicatif's bar on a terminal; elsewhere (a log, a batch job) a line
/// every [`PLAIN_EVERY`], so that a long run is never silent. A phase before the rollouts (the
/// GP's hyperparameter search) shows as its own bar; the rollouts' bar, and its ETA, start
/// afresh when the rollouts do.
struct Bar {
    /// Off a terminal, lines instead of the bar (which indicatif hides there).
    lines: bool,
    state: std::sync::Mutex<BarState>,
}

/// What [`Bar`] shows now.
struct BarState {
    /// The bar of the current phase or of the rollouts: a new one for each, so that its
    /// elapsed time and ETA count from its own start.
    bar: ProgressBar,
    /// When the current phase (or the rollouts) started, and the last line.
    started: Instant,
    last: Instant,
    /// The phase being shown (`None`: the rollouts, or nothing yet).
    phase: Option<String>,
    /// Rollouts done of total.
    done: u64,
    total: u64,
}

/// How often a run off a terminal reports.
const PLAIN_EVERY: Duration = Duration::from_secs(10);

fn new_bar(total: u64, template: &str) -> ProgressBar {
    ProgressBar::new(total)
        .with_style(ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()))
}

impl Bar {
    fn new() -> Self {
        let now = Instant::now();
        let state = BarState { bar: ProgressBar::hidden(), started: now, last: now, phase: None, done: 0, total: 0 };
        Self { lines: !std::io::stderr().is_terminal(), state: std::sync::Mutex::new(state) }
    }

    fn state(&self) -> std::sync::MutexGuard<'_, BarState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Clears the bar from the terminal (before the table is printed).
    fn finish(&self) {
        self.state().bar.finish_and_clear();
    }

    /// Replaces the bar shown by `bar`.
    fn show(s: &mut BarState, bar: ProgressBar) {
        s.bar.finish_and_clear();
        s.bar = bar;
    }
}

impl Progress for Bar {
    fn start(&self, total: u64) {
        // The rollouts' elapsed time and ETA count from here, not from the fit before them.
        let mut s = self.state();
        Self::show(
            &mut s,
            new_bar(total, "{spinner} rollouts {bar:40} {pos}/{len} {msg} [{elapsed_precise}, eta {eta}]"),
        );
        let now = Instant::now();
        (s.started, s.last, s.phase, s.done, s.total) = (now, now, None, 0, total);
    }
    fn inc(&self, n: u64) {
        let mut s = self.state();
        if s.phase.take().is_some() {
            // A phase between batches (the online GP's re-search) has ended.
            s.bar.set_message("");
        }
        s.bar.inc(n);
        s.done += n;
        if self.lines && s.last.elapsed() >= PLAIN_EVERY {
            s.last = Instant::now();
            eprintln!("rollouts {}/{} ({:.0} s)", s.done, s.total, s.started.elapsed().as_secs_f64());
        }
    }
    fn phase(&self, name: &str, done: u64, total: u64, detail: &str) {
        let mut s = self.state();
        if s.total > 0 {
            // Between batches of rollouts (the online GP re-searching its hyperparameters): said
            // on the rollouts' bar, which stays.
            if s.phase.as_deref() != Some(name) {
                (s.last, s.phase) = (Instant::now(), Some(name.to_string()));
                if self.lines {
                    eprintln!("rollouts {}/{}: {name} ({done}/{total} {detail})", s.done, s.total);
                }
            }
            s.bar.set_message(format!("({name}: {done}/{total} {detail})"));
            if self.lines && s.last.elapsed() >= PLAIN_EVERY {
                s.last = Instant::now();
                eprintln!("rollouts {}/{}: {name} ({done}/{total} {detail})", s.done, s.total);
            }
            return;
        }
        if s.phase.as_deref() != Some(name) {
            (s.started, s.phase) = (Instant::now(), Some(name.to_string()));
            let template = format!("{{spinner}} {name} {{bar:20}} {{pos}}/{{len}} {{msg}} [{{elapsed_precise}}]");
            Self::show(&mut s, new_bar(total, &template));
        }
        s.bar.set_position(done);
        s.bar.set_message(detail.to_string());
        if self.lines && s.last.elapsed() >= PLAIN_EVERY {
            s.last = Instant::now();
            eprintln!("{name}: {done}/{total} {detail} ({:.0} s)", s.started.elapsed().as_secs_f64());
        }
    }
}

pub fn batch_eval(a: BatchEvalArgs) -> Result<(), Error> {
    let (valid, data) = tasks::prepare_run(load(&a.cfg)?, RunData::default())?;
    let dir = Path::new(&valid.output.dir);
    check_output_dir(dir)?;
    let inputs: Vec<&Path> = [
        a.cfg.config.as_deref(),
        valid.demos.file.as_deref().map(Path::new),
        valid.promp.file.as_deref().map(Path::new),
    ]
    .into_iter()
    .flatten()
    .collect();
    for name in crate::report::OUTPUT_FILES.iter().chain(crate::report::CURVE_FILES.iter()) {
        crate::files::check_not_an_input(&dir.join(name), &inputs, "--out")?;
    }
    let bar = Bar::new();
    let ev = tasks::batch_eval(&valid, data, Engines::Configured, &bar)?;
    bar.finish();
    let written = ev.write_outputs(dir)?;
    if a.json {
        outln!("{}", json(&ev.summary(), false)?)?;
    } else {
        out!("{}", ev.table())?;
        let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
        outln!("wrote {}", names.join(", "))?;
    }
    Ok(())
}

pub fn simulate(a: SimulateArgs) -> Result<(), Error> {
    if !a.cfg.aliases.has("system") && a.cfg.config.is_none() && a.cfg.set.is_empty() {
        return Err(usage("--system", "simulate needs a system: --system, or --config or --set with [system]"));
    }
    let c = load(&a.cfg)?;
    let spec = tasks::SimulateSpec { state: a.state, torque: a.torque, steps: a.steps, dt: a.dt, substeps: a.substeps };
    let (states, dt) = tasks::simulate(&c, &spec)?;
    let mut out = format!("t{}\n", crate::system::state_columns(spec.torque.len()));
    for (k, y) in states.iter().enumerate() {
        out.push_str(&(k as f64 * dt).to_string());
        for v in y {
            out.push_str(&format!(",{v}"));
        }
        out.push('\n');
    }
    out!("{out}")?;
    Ok(())
}

pub fn demos(a: DemosArgs) -> Result<(), Error> {
    let mut c = load(&a.cfg)?;
    c.demos.n = a.n;
    c.validate()?;
    check_output_file(&a.out)?;
    let demos = tasks::demonstrations(&c)?;
    write_atomic(&a.out, demos.to_csv().as_bytes())?;
    let to = if crate::files::is_stdio(&a.out) { "stdout".to_string() } else { a.out.display().to_string() };
    eprintln!("wrote {} demonstrations of {} to {to}", a.n, c.system_label());
    Ok(())
}

pub fn fit(a: FitArgs) -> Result<(), Error> {
    let mut p = Config::embedded().promp;
    if let Some(m) = a.basis {
        p.basis = m;
    }
    if let Some(h) = a.width {
        p.width = h;
    }
    if let Some(l) = a.ridge {
        p.ridge = l;
    }
    if let Some(s) = a.obs_noise {
        p.obs_noise = s;
    }
    let mut c = Config::embedded();
    c.promp = p.clone();
    c.validate()?;
    check_output_file(&a.out)?;
    crate::files::check_not_an_input(&a.out, &[&a.demos], "--out")?;
    let demos = Demonstrations::read_csv(&a.demos)?;
    let promp = tasks::fit(&demos, &p)?;
    let (m, d) = (p.basis, demos.dof);
    let out = promp.to_json(&demos.times, p.ridge);
    write_atomic(&a.out, json(&out, true)?.as_bytes())?;
    eprintln!("fitted a ProMP ({d} joints, {} demos, M = {m}) to {}", demos.demos.len(), a.out.display());
    Ok(())
}

pub fn bench(a: BenchArgs) -> Result<(), Error> {
    if a.rollouts.contains(&0) {
        return Err(usage("--rollouts", "batch sizes must be at least 1"));
    }
    let mut config = load(&a.cfg)?;
    if a.cfg.config.is_none() && !a.cfg.aliases.has("system") && !a.cfg.set.iter().any(|s| s.starts_with("system.")) {
        (config.system.kind, config.system.links) = (crate::bench::BENCH_SYSTEM, None);
    }
    let valid = config.validate()?;
    let largest = a.rollouts.iter().copied().max().unwrap_or(1);
    let bytes = limits::rollout_bytes(largest, config.time.steps(), valid.system().dof(), largest.min(64), 0);
    check_memory(format!("a bench batch of {largest} rollouts"), bytes)?;
    let opts = crate::bench::BenchOptions {
        config,
        model: a.model,
        rollouts: a.rollouts,
        controller: matches!(a.controller, OnOff::On),
        split: true,
    };
    // A progress line on stderr per batch size, terminal or not (stdout stays the table or
    // the one JSON object): a run of minutes never stays silent.
    let progress = |line: &str| eprintln!("{line}");
    let engine = |backend: Backend| move |t: &TimeTerms<f64>| eval::configured_engine(backend, t);
    let (scalar, lanes, gpu) = (engine(Backend::CpuScalar), engine(Backend::Cpu), engine(Backend::Gpu));
    use BenchBackend::{All, Both, Cpu, CpuScalar, Gpu};
    let wants = |f: fn(&BenchBackend) -> bool| a.backend.iter().any(f);
    let engines: Vec<(&str, eval::MakeEngine)> = [
        (wants(|b| matches!(b, CpuScalar | All)), "cpu-f64", &scalar as eval::MakeEngine),
        (wants(|b| matches!(b, Cpu | Both | All)), "cpu-f64x4", &lanes),
        (wants(|b| matches!(b, Gpu | Both | All)), "gpu-f32", &gpu),
    ]
    .into_iter()
    .filter_map(|(wanted, label, make)| wanted.then_some((label, make)))
    .collect();
    if let Some(dir) = &a.plot {
        crate::files::check_output_dir(dir, &crate::bench::scaling::FILES)?;
        let reference = a.reference.as_deref().map(parse_reference).transpose()?;
        let scaling = crate::bench::scaling::measure(&opts, &engines, reference, &progress)?;
        let written = scaling.write(dir)?;
        outln!("wrote {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))?;
        return Ok(());
    }
    let mut rows = Vec::new();
    for (label, make) in engines {
        rows.extend(crate::bench::run(&opts, label, make, &progress)?);
    }
    let report = crate::bench::BenchReport { threads: rayon::current_num_threads(), rows };
    if a.json {
        outln!("{}", json(&report, false)?)?;
    } else {
        outln!(
            "promp-rollout bench: {} | model {} | controller {} | {} threads",
            opts.config.system_label(),
            opts.model.name(),
            if opts.controller { "on" } else { "off" },
            report.threads
        )?;
        out!("{}", report.table())?;
    }
    Ok(())
}

/// `--reference LABEL:ROLLOUTS:RATE`.
fn parse_reference(text: &str) -> Result<crate::bench::scaling::Reference, Error> {
    let bad = || usage("--reference", "expected LABEL:ROLLOUTS:RATE with positive numbers, e.g. mujoco:2000:31700");
    let mut parts = text.rsplitn(3, ':');
    let (Some(rate), Some(rollouts), Some(label)) = (parts.next(), parts.next(), parts.next()) else {
        return Err(bad());
    };
    let num = |s: &str| s.trim().parse::<f64>().ok().filter(|v| v.is_finite() && *v > 0.0);
    match (num(rollouts), num(rate)) {
        (Some(rollouts), Some(rate)) if !label.is_empty() => {
            Ok(crate::bench::scaling::Reference { label: label.to_string(), rollouts, rate })
        }
        _ => Err(bad()),
    }
}

pub fn reproduce(a: ReproduceArgs) -> Result<(), Error> {
    use crate::reproduce::{Checkpoints, Options, Part, checkpoint::CHECKPOINTS, reproduce_part};
    let mut options = Options::scaled(a.quick, a.seeds)?;
    options.set = a.set;
    options.only = a.only;
    options.check()?;
    let dir = a.out.unwrap_or_else(|| PathBuf::from("out/reproduce"));
    check_output_dir(&dir)?;
    let log = |line: &str| eprintln!("{line}");
    let (checkpoints, part) = if a.collect.is_empty() {
        let part = a.shard.map_or(Part::All, Part::Shard);
        (Checkpoints::default().open(&dir, a.resume, a.force)?, part)
    } else {
        (Checkpoints::read(&a.collect)?, Part::Collected)
    };
    let Some(result) = reproduce_part(&options, checkpoints, part, &log, &crate::eval::Silent)? else {
        let s = a.shard.map_or(String::new(), |s| format!("shard {}/{}", s.index, s.count));
        outln!("{s}: wrote {}; merge the shards with reproduce --collect DIR...", dir.join(CHECKPOINTS).display())?;
        return Ok(());
    };
    let written = result.write(&dir)?;
    outln!("| figure | matches the thesis: thesis' controller | project's controller | why (thesis' controller) |")?;
    outln!("|---|---|---|---|")?;
    for e in &result.experiments {
        outln!("| {} | {} | {} | {} |", e.experiment.id, e.matches.word(), e.matches_best.word(), e.why)?;
    }
    let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    outln!(
        "wall {:.0} s ({:.0} s of runs, summed); wrote {}",
        result.wall_seconds,
        result.run_seconds,
        names.join(", ")
    )?;
    Ok(())
}
