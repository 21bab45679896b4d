//! The command line end to end: outputs, `--json`, and one clear line with exit code 2 for
//! every bad input of DESIGN §6.

mod common;

use common::{bin, tmp};
use std::path::Path;
use std::process::Output;

fn run(args: &[&str]) -> Output {
    bin().args(args).output().unwrap()
}

/// Exit code 2, nothing on stdout, exactly one line on stderr that mentions `needle`.
fn assert_bad_input(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.to_lowercase().contains(&needle.to_lowercase()), "expected {needle:?} in {stderr}");
    assert!(lines.len() == 1 || stderr.contains("Usage"), "more than one line: {stderr}");
    assert!(out.stdout.is_empty(), "stdout: {}", String::from_utf8_lossy(&out.stdout));
}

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
        "rollout_steps_per_second",
        "config",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["system"], "pendulum");
    assert_eq!(v["rollouts"], 20);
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
    // One demonstration and no observation noise: Σ_t = 0.
    std::fs::write(&cfg, "[demos]\nn = 1\n[promp]\nobs_noise = 0.0\n[model]\nkind = \"analytic\"\n").unwrap();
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
