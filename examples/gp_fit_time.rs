//! Wall time of [`GpInverseDynamics::fit`] on the data of the thesis' GP comparison (§4.4):
//! the double pendulum from 5 demonstrations (d = 6, 1500 samples) or the quad pendulum from
//! 10 (d = 12, 3000 samples), 3 s at dt = 10 ms, seed 1. There `n = 250·d`, so the
//! hyperparameters are searched on every sample; the same data, dumped with `--dump`, is what
//! `benches/gp_reference.py timing` gives scikit-learn.
//!
//! ```text
//! cargo run --release --example gp_fit_time -- double|quad [--restarts R] [--dump FILE.json]
//! ```
//!
//! Prints the fit time, each joint's search (LML, evaluations, hyperparameters) and the relative
//! RMS error of `u` on 3 held-out demonstrations (seed 2).

use std::time::Instant;

use promp_rollout::demo::{DemoSpec, Demonstrations, preset_via_points, tracking_gains};
use promp_rollout::model::Samples;
use promp_rollout::model::gp::{GpConfig, GpInverseDynamics};
use promp_rollout::rng::Rng;
use promp_rollout::system::{Chain, System};

fn demos(system: &System, n: usize, seed: u64) -> Samples {
    let (via, noise) = preset_via_points(system);
    let times: Vec<f64> = (0..=300).map(|k| k as f64 * 0.01).collect();
    let spec = DemoSpec {
        via_points: &via,
        via_noise: &noise,
        gains: tracking_gains(system, 0.01, &via),
        feedforward: false,
        torque_noise: vec![0.0; system.dof()],
        times: &times,
        dt: 0.01,
        substeps: 10,
    };
    Demonstrations::generate(system, &spec, n, Rng::new(seed)).samples()
}

/// `[y; q̈]` and `u` of every sample, flat, as JSON for the Python reference.
fn dump(path: &str, samples: &Samples, restarts: usize) -> std::io::Result<()> {
    let dof = samples.dof();
    let mut x = Vec::with_capacity(samples.len() * 3 * dof);
    let mut u = Vec::with_capacity(samples.len() * dof);
    for s in samples.iter() {
        x.extend_from_slice(s.y);
        x.extend((0..dof).map(|i| s.ydot[2 * i + 1]));
        u.extend_from_slice(s.u);
    }
    let json = serde_json::json!({ "dof": dof, "restarts": restarts, "x": x, "u": u });
    std::fs::write(path, json.to_string())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (chain, n_demos) = match args.first().map(String::as_str) {
        Some("double") => (Chain::double_pendulum(9.81), 5),
        Some("quad") => (Chain::quad_pendulum(9.81), 10),
        _ => return Err("usage: gp_fit_time double|quad [--restarts R] [--dump FILE.json]".into()),
    };
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1));
    let mut cfg = GpConfig::default();
    if let Some(r) = value("--restarts") {
        cfg.restarts = r.parse()?;
    }
    let system = System::Chain(chain);
    let dof = system.dof();
    let train = demos(&system, n_demos, 1);
    if let Some(path) = value("--dump") {
        dump(path, &train, cfg.restarts)?;
    }
    println!(
        "{} samples, d = {}, {} starts per joint, {} threads",
        train.len(),
        3 * dof,
        1 + cfg.restarts,
        rayon::current_num_threads()
    );
    let t0 = Instant::now();
    let model = GpInverseDynamics::fit(dof, &train, &cfg, 1)?;
    let seconds = t0.elapsed().as_secs_f64();
    let mut evaluations = 0;
    for (i, fit) in model.hyper_fits().iter().enumerate() {
        evaluations += fit.evaluations;
        let ell: Vec<String> = fit.hyper.length_scales.iter().map(|l| format!("{l:.3}")).collect();
        println!(
            "joint {i}: lml {:.4}, {} evaluations, {} iterations, sigma_f {:.4}, sigma_n {:.4}, l [{}] ({})",
            fit.lml,
            fit.evaluations,
            fit.iterations,
            fit.hyper.signal_sd,
            fit.hyper.noise_sd,
            ell.join(" "),
            fit.stop
        );
    }
    println!(
        "fit: {seconds:.1} s, {evaluations} evaluations ({:.3} s each on one thread)",
        seconds * rayon::current_num_threads() as f64 / evaluations as f64
    );
    let held_out = demos(&system, 3, 2);
    let (mut err, mut norm, mut u) = (vec![0.0; dof], vec![0.0; dof], vec![0.0; dof]);
    let mut qdd = vec![0.0; dof];
    for s in held_out.iter() {
        for (i, q) in qdd.iter_mut().enumerate() {
            *q = s.ydot[2 * i + 1];
        }
        model.inverse(s.y, &qdd, &mut u);
        for i in 0..dof {
            err[i] += (u[i] - s.u[i]).powi(2);
            norm[i] += s.u[i].powi(2);
        }
    }
    let rel: Vec<String> = err.iter().zip(&norm).map(|(e, n)| format!("{:.2e}", (e / n).sqrt())).collect();
    println!("held-out relative rms error of u per joint: [{}]", rel.join(" "));
    Ok(())
}
