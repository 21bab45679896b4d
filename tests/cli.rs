//! The command line end to end: outputs, `--json`, and one clear line with exit code 2 for
//! every bad input (README, Command line).

mod common;

use common::{assert_bad_input, bin, run, tmp};
use std::path::Path;
use std::process::Output;

fn no_outputs(dir: &Path) {
    for f in ["summary.json", "rollouts.csv", "distribution.svg"] {
        assert!(!dir.join(f).exists(), "{f} left behind");
    }
}

#[test]
fn batch_eval_writes_table_and_files() {
    let dir = tmp("ok");
    let out = run(&[
        "batch-eval",
        "--system",
        "linear",
        "--model",
        "analytic",
        "--rollouts",
        "40",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("dist_error") && stdout.contains("diverged_fraction"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(summary["dist_error"].as_f64().unwrap() > 0.0);
    let csv = std::fs::read_to_string(dir.join("rollouts.csv")).unwrap();
    assert!(csv.starts_with("model,rollout,t,q1,dq1,q2,dq2,u1,u2,diverged\n"));
    assert_eq!(csv.lines().count(), 1 + 40 * 301);
    let svg = std::fs::read_to_string(dir.join("distribution.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("joint 2"));
}

/// `rollouts.csv` is formatted in parallel chunks of trajectories (`Evaluation::rollouts_csv`):
/// more than one chunk (256) of the run's and the baseline's rollouts come out whole and in
/// order, the run's first, rollouts ascending, times ascending within each.
#[test]
fn rollouts_csv_keeps_its_order_across_chunks() {
    let dir = tmp("csv-order");
    let n = 150;
    let out = run(&[
        "batch-eval",
        "--system",
        "pendulum",
        "--rollouts",
        &n.to_string(),
        "--set",
        &format!("output.csv_rollouts={n}"),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(dir.join("rollouts.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2 * n * 301);
    for (i, row) in rows.iter().enumerate() {
        let (trajectory, step) = (i / 301, i % 301);
        let model = if trajectory < n { "weighted" } else { "analytic" };
        assert_eq!(row[0], model, "row {i}");
        assert_eq!(row[1], (trajectory % n).to_string(), "row {i}");
        let t: f64 = row[2].parse().unwrap();
        assert!((t - step as f64 * 0.01).abs() < 1e-9, "row {i}: t = {t}");
    }
}

#[test]
fn json_flag_prints_exactly_one_object() {
    let dir = tmp("json");
    let out = run(&[
        "batch-eval",
        "--system",
        "pendulum",
        "--model",
        "analytic",
        "--rollouts",
        "20",
        "--json",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.trim().lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    for key in [
        "dist_error",
        "dist_error_max",
        "diverged_fraction",
        "backend",
        "wall_seconds",
        "fit_seconds",
        "rollout_steps_per_second",
        "config",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["system"], "pendulum");
    assert_eq!(v["rollouts"], 20);
    // 3 s of 10 ms: 300 control steps (as bench counts them) at 301 time points.
    assert_eq!((v["steps"].as_u64(), v["time_points"].as_u64()), (Some(300), Some(301)));
    let (wall, fit) = (v["wall_seconds"].as_f64().unwrap(), v["fit_seconds"].as_f64().unwrap());
    assert!(fit > 0.0 && wall > fit, "the whole run ({wall} s) includes the fit ({fit} s)");
}

#[test]
fn simulate_prints_one_row_per_step_with_header() {
    let out = run(&["simulate", "--system", "pendulum", "--state", "0.5,0", "--torque", "0", "--steps", "10"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "t,q1,dq1");
    assert_eq!(lines.len(), 12);
    assert!(lines[1].starts_with("0,0.5,0"));
    // Gravity pulls the pendulum back towards q = 0.
    let q_end: f64 = lines[11].split(',').nth(1).unwrap().parse().unwrap();
    assert!(q_end < 0.5);
}

#[test]
fn demos_then_fit_round_trip() {
    let dir = tmp("fit");
    let csv = dir.join("demos.csv");
    let out = run(&["demos", "--system", "double-pendulum", "--n", "4", "--seed", "3", "--out", csv.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json = dir.join("promp.json");
    let out = run(&["fit", "--demos", csv.to_str().unwrap(), "--basis", "20", "--out", json.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    assert_eq!(v["basis"], 20);
    assert_eq!(v["mu_w"].as_array().unwrap().len(), 40);
    assert_eq!(v["sigma_w"].as_array().unwrap().len(), 40);
    assert_eq!(v["state_mean"][0].as_array().unwrap().len(), 4);
    assert_eq!(v["state_std"].as_array().unwrap().len(), 301);
}

#[test]
fn unknown_system_is_rejected() {
    let out = run(&["batch-eval", "--system", "triple-pendulum"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("triple-pendulum"));
}

#[test]
fn zero_counts_are_rejected() {
    let dir = tmp("zero");
    let d = dir.to_str().unwrap();
    assert_bad_input(&run(&["batch-eval", "--rollouts", "0", "--out", d]), "rollouts.n");
    assert_bad_input(&run(&["batch-eval", "--demos", "0", "--out", d]), "demos.n");
    assert_bad_input(
        &run(&["simulate", "--system", "linear", "--state", "0,0,0,0", "--torque", "0,0", "--steps", "0"]),
        "--steps",
    );
    no_outputs(&dir);
}

#[test]
fn bad_via_points_and_seed_counts_are_rejected() {
    let dir = tmp("via");
    let d = dir.to_str().unwrap();
    for (via, key) in [("1.5", "--via"), ("1.5:x,0", "--via"), ("9:0.1,0.2", "promp.via"), ("1:0.1", "promp.via")] {
        assert_bad_input(&run(&["batch-eval", "--via", via, "--out", d]), key);
    }
    assert_bad_input(&run(&["batch-eval", "--via", "1:0.1,0.2:-1", "--out", d]), "std");
    no_outputs(&dir);
    assert_bad_input(&run(&["reproduce", "--seeds", "0", "--out", d]), "--seeds");
}

#[test]
fn bad_settings_and_pushes_are_rejected() {
    let dir = tmp("set");
    let d = dir.to_str().unwrap();
    for (set, needle) in [
        ("control.pd_gain=1", "control.pd_gain"),
        ("control.pd=maybe", "control.pd"),
        ("no-equals-sign", "KEY=VALUE"),
        ("verdict.p_min=2", "verdict.p_min"),
        ("model.b_scale=0", "model.b_scale"),
        ("demos.torque_noise=-1", "demos.torque_noise"),
    ] {
        assert_bad_input(&run(&["batch-eval", "--set", set, "--out", d]), needle);
    }
    for (push, needle) in [("1.0", "--push"), ("1.0:5", "control.push"), ("9:1,1", "control.push")] {
        assert_bad_input(&run(&["batch-eval", "--push", push, "--out", d]), needle);
    }
    assert_bad_input(&run(&["batch-eval", "--push", "1:1,1", "--online", "--out", d]), "offline");
    assert_bad_input(&run(&["batch-eval", "--push", "1:1,1", "--backend", "gpu", "--out", d]), "cpu");
    assert_bad_input(&run(&["reproduce", "--only", "fig9.9", "--out", d]), "fig9.9");
    no_outputs(&dir);
    // A setting changes the run exactly as the same key in a file does.
    let cfg = write(&dir, "c.toml", "[control]\npd_gain_scale = 0.5\n[rollouts]\nn = 20\n");
    let json = |args: &[&str]| -> serde_json::Value {
        let out = run(args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let by_file = json(&["batch-eval", "--json", "--config", &cfg, "--out", d]);
    let by_set =
        json(&["batch-eval", "--json", "--set", "control.pd_gain_scale=0.5", "--set", "rollouts.n=20", "--out", d]);
    assert_eq!(by_file["dist_error"], by_set["dist_error"]);
    assert_eq!(by_file["config"], by_set["config"]);
}

#[test]
fn wrong_state_length_is_rejected() {
    assert_bad_input(
        &run(&["simulate", "--system", "pendulum", "--state", "0,0,1", "--torque", "0", "--steps", "3"]),
        "--state",
    );
}

#[test]
fn too_few_samples_for_the_neighbourhood_is_rejected() {
    let dir = tmp("knn");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, "[model]\nkind = \"weighted\"\nneighbours = 5000\n[demos]\nn = 2\n").unwrap();
    let out = run(&["batch-eval", "--config", cfg.to_str().unwrap(), "--out", dir.join("o").to_str().unwrap()]);
    assert_bad_input(&out, "K + 1");
    no_outputs(&dir.join("o"));
}

#[test]
fn nan_in_demonstration_csv_is_rejected() {
    let dir = tmp("nan");
    let csv = dir.join("d.csv");
    std::fs::write(&csv, "demo,t,q1,dq1,u1\n0,0,0.1,0,1\n0,0.01,NaN,0,\n").unwrap();
    let json = dir.join("p.json");
    assert_bad_input(&run(&["fit", "--demos", csv.to_str().unwrap(), "--out", json.to_str().unwrap()]), "line 3");
    assert!(!json.exists());
}

#[test]
fn unknown_config_key_is_rejected() {
    let dir = tmp("key");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, "[rollouts]\ncount = 3\n").unwrap();
    assert_bad_input(
        &run(&["batch-eval", "--config", cfg.to_str().unwrap(), "--out", dir.join("o").to_str().unwrap()]),
        "count",
    );
    no_outputs(&dir.join("o"));
}

#[test]
fn singular_covariance_is_rejected() {
    let dir = tmp("singular");
    let cfg = dir.join("c.toml");
    // Two identical demonstrations (no via-point or torque noise) and no observation noise:
    // Σ_t = 0.
    let text = "[demos]\nn = 2\nvia_noise = [0.0, 0.0, 0.0, 0.0, 0.0]\ntorque_noise = 0.0\n[promp]\nobs_noise = 0.0\n\
                [model]\nkind = \"analytic\"\n";
    std::fs::write(&cfg, text).unwrap();
    assert_bad_input(
        &run(&["batch-eval", "--config", cfg.to_str().unwrap(), "--out", dir.join("o").to_str().unwrap()]),
        "singular",
    );
    no_outputs(&dir.join("o"));
}

#[test]
fn missing_config_file_is_rejected() {
    assert_bad_input(&run(&["batch-eval", "--config", "/nonexistent/x.toml"]), "cannot read config");
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn overflowing_step_counts_are_rejected() {
    let dir = tmp("steps");
    let out = dir.join("o");
    for (name, time) in [("dt.toml", "dt = 1e-300"), ("dur.toml", "duration = 1e300")] {
        let cfg = write(&dir, name, &format!("[time]\n{time}\n"));
        assert_bad_input(&run(&["batch-eval", "--config", &cfg, "--out", out.to_str().unwrap()]), "time.dt");
        let csv = dir.join("d.csv");
        assert_bad_input(&run(&["demos", "--config", &cfg, "--n", "2", "--out", csv.to_str().unwrap()]), "time.dt");
        assert!(!csv.exists());
    }
    no_outputs(&out);
}

#[test]
fn non_finite_results_are_errors() {
    let dir = tmp("nonfinite");
    let sim = run(&["simulate", "--system", "pendulum", "--state", "0,0", "--torque", "1e308", "--steps", "3"]);
    assert_bad_input(&sim, "not finite");
    let cfg = write(&dir, "g.toml", "[system]\ngravity = 1e300\n");
    let csv = dir.join("d.csv");
    assert_bad_input(&run(&["demos", "--config", &cfg, "--n", "2", "--out", csv.to_str().unwrap()]), "not finite");
    assert!(!csv.exists());
    // Not blamed on promp.obs_noise, which is already > 0.
    let out = dir.join("o");
    let ev = run(&["batch-eval", "--config", &cfg, "--model", "analytic", "--out", out.to_str().unwrap()]);
    assert_bad_input(&ev, "not finite");
    assert!(!String::from_utf8_lossy(&ev.stderr).contains("obs_noise"));
    assert!(!out.exists(), "a failed run creates no output directory");
    let big =
        write(&dir, "big.csv", "demo,t,q1,dq1,u1\n0,0,1e308,0,1\n0,0.01,-1e308,0,\n1,0,-1e308,0,1\n1,0.01,1e308,0,\n");
    let json = dir.join("p.json");
    // Values no movement has are named where they are, before any fit.
    let fit = run(&["fit", "--demos", &big, "--basis", "2", "--out", json.to_str().unwrap()]);
    assert_bad_input(&fit, "line 2, column q1: 1e308 is beyond ±1e6");
    assert!(!json.exists());
}

fn fit_json(csv: &str, json: &Path) -> serde_json::Value {
    let out = run(&["fit", "--demos", csv, "--basis", "10", "--out", json.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

#[test]
fn fit_honours_the_time_offset() {
    let dir = tmp("offset");
    let csv = dir.join("d.csv");
    let out = run(&["demos", "--system", "pendulum", "--n", "4", "--out", csv.to_str().unwrap()]);
    assert!(out.status.success());
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut shifted = String::new();
    for (i, line) in text.lines().enumerate() {
        let mut f: Vec<String> = line.split(',').map(String::from).collect();
        if i > 0 {
            f[1] = (f[1].parse::<f64>().unwrap() + 100.0).to_string();
        }
        shifted.push_str(&f.join(","));
        shifted.push('\n');
    }
    let late = write(&dir, "late.csv", &shifted);
    let a = fit_json(csv.to_str().unwrap(), &dir.join("a.json"));
    let b = fit_json(&late, &dir.join("b.json"));
    assert_eq!(b["centres"][0].as_f64().unwrap(), 100.0);
    let (ma, mb) = (a["state_mean"].as_array().unwrap(), b["state_mean"].as_array().unwrap());
    let worst =
        ma.iter().zip(mb).map(|(x, y)| (x[0].as_f64().unwrap() - y[0].as_f64().unwrap()).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-6, "mean differs by {worst} rad");
}

#[test]
fn requests_beyond_memory_or_use_are_refused() {
    let dir = tmp("limits");
    let csv = dir.join("d.csv");
    let d = csv.to_str().unwrap();
    assert_bad_input(&run(&["demos", "--system", "pendulum", "--n", "100000000", "--out", d]), "memory");
    assert!(!csv.exists());
    assert!(run(&["demos", "--system", "pendulum", "--n", "2", "--out", d]).status.success());
    let json = dir.join("p.json");
    assert_bad_input(&run(&["fit", "--demos", d, "--basis", "100000000", "--out", json.to_str().unwrap()]), "memory");
    assert!(!json.exists());
    assert_bad_input(&run(&["bench", "--rollouts", "100000000"]), "memory");
    let sim = ["simulate", "--system", "pendulum", "--state", "0,0", "--torque", "0"];
    assert_bad_input(&run(&[&sim[..], &["--steps", "100000000"]].concat()), "--steps");
    assert_bad_input(&run(&[&sim[..], &["--steps", "3", "--substeps", "1000000000000"]].concat()), "--substeps");
    let cfg = write(&dir, "s.toml", "[time]\nsubsteps = 1000000000000\n");
    assert_bad_input(
        &run(&["batch-eval", "--config", &cfg, "--out", dir.join("o").to_str().unwrap()]),
        "time.substeps",
    );
    // More threads than cores do not help: clamped with a warning.
    let out = run(&[&["--threads", "100000"][..], &sim[..], &["--steps", "3"]].concat());
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("warning: --threads 100000"));
}

#[test]
fn output_location_is_checked_first_and_written_whole() {
    let dir = tmp("outloc");
    let file = write(&dir, "file", "x");
    let fast = ["batch-eval", "--system", "linear", "--model", "analytic", "--rollouts", "10"];
    assert_bad_input(&run(&[&fast[..], &["--out", &file]].concat()), "not a directory");
    let out = dir.join("o");
    std::fs::create_dir_all(out.join("rollouts.csv")).unwrap();
    assert_bad_input(&run(&[&fast[..], &["--out", out.to_str().unwrap()]].concat()), "rollouts.csv");
    assert!(!out.join("summary.json").exists());
    let csv = dir.join("missing").join("d.csv");
    assert_bad_input(&run(&["demos", "--n", "2", "--out", csv.to_str().unwrap()]), "does not exist");
    assert_bad_input(&run(&["fit", "--demos", "/nonexistent.csv", "--out", dir.to_str().unwrap()]), "directory");
    // An offline run removes the learning curve an earlier online run left.
    let both = dir.join("both");
    let o = both.to_str().unwrap();
    let online = ["batch-eval", "--system", "linear", "--model", "linear", "--rollouts", "20"];
    let r = run(&[&online[..], &["--online", "--online-batch", "10", "--out", o]].concat());
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(both.join("learning_curve.csv").exists());
    assert!(run(&[&online[..], &["--out", o]].concat()).status.success());
    assert!(!both.join("learning_curve.csv").exists() && !both.join("learning_curve.svg").exists());
    assert!(both.join("summary.json").exists());
}

const CHAIN: &str = "[system]\nkind = \"chain\"\nlinks = [{ mass = 1.0, length = 1.0 }, { mass = 1.0, length = 0.5 }, \
                     { mass = 0.5, length = 0.5 }]\n";

#[test]
fn simulate_checks_its_own_flags_and_honours_a_chain() {
    let sim = ["simulate", "--system", "pendulum", "--state", "0.1,0", "--torque", "0"];
    let out = run(&[&sim[..], &["--dt", "1e-6", "--steps", "2"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(String::from_utf8(out.stdout).unwrap().lines().count(), 4);
    assert_bad_input(&run(&[&sim[..], &["--dt", "inf", "--steps", "2"]].concat()), "--dt");
    let dir = tmp("chain");
    let cfg = write(&dir, "chain.toml", CHAIN);
    let out = run(&["simulate", "--config", &cfg, "--state", "0.1,0,0,0,0,0", "--torque", "0,0,0", "--steps", "2"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8(out.stdout).unwrap().starts_with("t,q1,dq1,q2,dq2,q3,dq3\n"));
    let bad = run(&["simulate", "--config", &cfg, "--state", "0,0", "--torque", "0", "--steps", "2"]);
    assert_bad_input(&bad, "chain of 3 links");
    let out = run(&["bench", "--config", &cfg, "--rollouts", "2"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("chain of 3 links"));
    // Progress lines although stderr is a pipe.
    assert!(String::from_utf8_lossy(&out.stderr).contains("bench: cpu-f64x4, 2 rollouts"));
}

#[test]
fn help_required_flags_and_ignored_options() {
    for (cmd, flags) in [
        ("simulate", &["--steps", "--config"][..]),
        ("demos", &["--n", "--seed", "--out", "--config"]),
        ("fit", &["--out"]),
    ] {
        let help = String::from_utf8(run(&[cmd, "-h"]).stdout).unwrap();
        for flag in flags {
            let line = help.lines().find(|l| l.trim_start().starts_with(flag)).unwrap();
            assert!(line.trim().len() > flag.len() + 12, "{cmd} {flag} has no help: {line:?}");
        }
    }
    let help = String::from_utf8(run(&["simulate", "--help"]).stdout).unwrap();
    assert!(help.contains("--state <STATE>") && !help.contains("[--state"), "{help}");
    let out = run(&["simulate", "--system", "pendulum", "--steps", "2"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--state"));
    assert_bad_input(&run(&["batch-eval", "--online-batch", "5"]), "--online-batch");
    let dir = tmp("dash");
    let out =
        run(&["batch-eval", "--system", "linear", "--model", "analytic", "--rollouts", "10", "--no-pd", "--no-clip"]
            .iter()
            .copied()
            .chain(["--out", dir.to_str().unwrap()])
            .collect::<Vec<_>>());
    let table = String::from_utf8(out.stdout).unwrap();
    // One sign for "does not apply": an action that is off and a metric a run has none of.
    for metric in ["pd_share", "pred_err_B"] {
        let row = table.lines().find(|l| l.starts_with(metric)).unwrap();
        assert!(row.trim_end().ends_with(" -"), "{row}");
    }
    assert!(!table.contains('–'), "{table}");
}

#[test]
fn gpu_runs_are_quiet_without_a_runtime_dir() {
    let dir = tmp("quiet");
    let out = bin()
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .args(["batch-eval", "--system", "linear", "--model", "analytic", "--rollouts", "8", "--backend", "gpu"])
        .args(["--json", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() && stderr.contains("adapter") && !common::gpu_required() {
        eprintln!("skipping gpu_runs_are_quiet_without_a_runtime_dir: {stderr}");
        return;
    }
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.trim().is_empty(), "stderr: {stderr}");
}

/// The summary's numbers (no config echo, no wall-clock fields).
fn summary_numbers(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let o = v.as_object_mut().unwrap();
    for k in ["config", "wall_seconds", "fit_seconds", "rollout_steps_per_second"] {
        o.remove(k);
    }
    v
}

#[test]
fn users_own_demonstrations_and_promp() {
    let dir = tmp("userdata");
    let csv = dir.join("d.csv");
    let c = csv.to_str().unwrap();
    let made = run(&["demos", "--system", "double-pendulum", "--n", "5", "--seed", "1", "--out", c]);
    assert!(made.status.success());
    let base = ["batch-eval", "--system", "double-pendulum", "--rollouts", "16", "--seed", "1", "--json"];
    let o = |n: &str| dir.join(n).to_str().unwrap().to_string();
    let own = summary_numbers(&run(&[&base[..], &["--out", &o("a")]].concat()));
    let file = summary_numbers(&run(&[&base[..], &["--demos-file", c, "--out", &o("b")]].concat()));
    assert_eq!(own, file, "the project's own demos fed back must give the same numbers");
    let json = o("p.json");
    assert!(run(&["fit", "--demos", c, "--out", &json]).status.success());
    let with_promp =
        summary_numbers(&run(&[&base[..], &["--demos-file", c, "--promp", &json, "--out", &o("c")]].concat()));
    assert_eq!(own, with_promp, "fit's ProMP of the same demos must give the same numbers");
    // Positions only: fine for fit and the analytic model; learned models need u.
    let text = std::fs::read_to_string(&csv).unwrap();
    let positions: String = text
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            format!("{},{},{},{}\n", f[0], f[1], f[2], f[4])
        })
        .collect();
    let q = write(&dir, "q.csv", &positions);
    assert!(run(&["fit", "--demos", &q, "--out", &o("q.json")]).status.success());
    let analytic =
        run(&[&base[..], &["--demos-file", &q, "--model", "analytic", "--no-clip", "--out", &o("d")]].concat());
    assert!(analytic.status.success(), "{}", String::from_utf8_lossy(&analytic.stderr));
    assert_bad_input(&run(&[&base[..], &["--demos-file", &q, "--out", &o("e")]].concat()), "no u columns");
    // A ProMP on another time grid is refused.
    let short = write(&dir, "short.toml", "[time]\nduration = 1.0\n");
    let s = o("s.csv");
    assert!(
        run(&["demos", "--config", &short, "--system", "double-pendulum", "--n", "3", "--out", &s]).status.success()
    );
    assert!(run(&["fit", "--demos", &s, "--out", &o("s.json")]).status.success());
    assert_bad_input(&run(&[&base[..], &["--promp", &o("s.json"), "--out", &o("f")]].concat()), "time grid");
    no_outputs(&dir.join("f"));
}

/// Verdicts are booleans with a reason, never null: with one rollout (no dist_error), when
/// every learned rollout diverges (`neighbours = 1`), and against a baseline that itself
/// diverged (a basis too narrow for the time grid).
#[test]
fn verdicts_are_booleans_with_a_reason() {
    let dir = tmp("verdicts");
    let verdict = |extra: &[&str], config: Option<&str>| {
        let mut args = vec!["batch-eval", "--json", "--out", dir.to_str().unwrap()];
        args.extend_from_slice(extra);
        let path;
        if let Some(text) = config {
            path = write(&dir, "c.toml", text);
            args.extend(["--config", &path]);
        }
        let out = run(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        for key in ["reproduces", "reproduces_thesis"] {
            assert!(v[key].is_boolean(), "{key}: {v}");
        }
        v
    };
    let one = verdict(&["--rollouts", "1"], None);
    assert_eq!(one["reproduces"], false);
    assert!(one["reproduces_reason"].as_str().unwrap().contains("no dist_error"), "{one}");

    // Measured: every rollout diverges.
    let all = verdict(&["--rollouts", "20"], Some("[model]\nneighbours = 1\n[control]\npd = false\nclip = false\n"));
    assert_eq!(all["diverged_fraction"], 1.0, "{all}");
    assert_eq!(all["reproduces"], false);
    assert!(all["reproduces_reason"].as_str().unwrap().contains("0 of 20 rollouts kept"), "{all}");

    // Under the thesis' law this basis makes the analytic baseline diverge (measured 96 %, on
    // noise-free demonstrations).
    let narrow = verdict(
        &["--rollouts", "50", "--law", "continuous", "--set", "demos.torque_noise=0"],
        Some("[promp]\nbasis = 200\nwidth = 0.001\nridge = 1e-12\n[control]\npd_reference = \"thesis\"\n"),
    );
    assert!(narrow["baseline"]["diverged_fraction"].as_f64().unwrap() > 0.5, "{narrow}");
    assert_eq!(narrow["reproduces_thesis"], false);
    let why = narrow["reproduces_thesis_reason"].as_str().unwrap();
    assert!(why.contains("baseline itself diverged"), "{why}");
}
