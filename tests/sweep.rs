//! `promp-rollout sweep` end to end: rows equal to separate `batch-eval`s bit for bit,
//! resume after a killed sweep (no run lost, none repeated), shards collected equal to one
//! sweep, and bad grids refused before any run.

mod common;

use common::{assert_bad_input, bin, run, tmp};
use serde_json::Value;
use std::path::Path;

/// A tiny grid: the pendulum over 1 s, 20 rollouts, two demonstration counts × three seeds.
const GRID: &str = "[set]\n\"system.kind\" = \"pendulum\"\n\"time.duration\" = 1.0\n\"rollouts.n\" = 20\n\
                    \"model.kind\" = \"weighted\"\n[grid]\n\"demos.n\" = [3, 4]\nseed = [1, 2, 3]\n";

/// `v` without what depends on the machine's load (wall times, rates) or where it was
/// written.
fn numbers(mut v: Value) -> Value {
    fn strip(v: &mut Value) {
        if let Value::Object(m) = v {
            m.retain(|k, _| !k.ends_with("seconds") && !k.ends_with("per_second"));
            m.values_mut().for_each(strip);
        }
    }
    strip(&mut v);
    if let Some(out) = v.pointer_mut("/config/output/dir") {
        *out = Value::Null;
    }
    v
}

fn rows(dir: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(dir.join("runs.jsonl")).unwrap();
    text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn write_grid(dir: &Path, text: &str) -> String {
    let path = dir.join("grid.toml");
    std::fs::write(&path, text).unwrap();
    path.display().to_string()
}

#[test]
fn rows_are_the_runs_of_batch_eval_bit_for_bit() {
    let dir = tmp("sweep-equal");
    let grid = write_grid(&dir, GRID);
    let out = dir.join("out");
    let o = run(&["sweep", &grid, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = rows(&out);
    assert_eq!(rows.len(), 6);
    for row in &rows {
        assert_eq!(row["status"], "ok", "{row}");
        let (n, seed) = (row["point"]["demos.n"].to_string(), row["point"]["seed"].to_string());
        let sets = ["system.kind=pendulum", "time.duration=1.0", "rollouts.n=20", "model.kind=weighted"];
        let mut args = vec!["batch-eval", "--json", "--out"];
        let single = dir.join(format!("single-{n}-{seed}"));
        args.push(single.to_str().unwrap());
        for s in sets {
            args.extend(["--set", s]);
        }
        let (n_set, seed_set) = (format!("demos.n={n}"), format!("seed={seed}"));
        args.extend(["--set", &n_set, "--set", &seed_set]);
        let b = run(&args);
        assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
        let single: Value = serde_json::from_slice(&b.stdout).unwrap();
        assert_eq!(numbers(row["summary"].clone()), numbers(single), "point {}", row["point"]);
    }
    // results.csv: a header and one line per run, the varied keys after the status.
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 7);
    assert!(lines[0].starts_with("index,run_id,status,demos.n,seed,system,model,"), "{}", lines[0]);
    assert!(std::fs::read_to_string(out.join("sweep.svg")).unwrap().contains("dist_error vs demos.n"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_sweep_resumes_without_losing_or_repeating_a_run() {
    let dir = tmp("sweep-resume");
    let grid = write_grid(&dir, &GRID.replace("seed = [1, 2, 3]", "seed = [1, 2, 3, 4, 5, 6]"));
    let out = dir.join("out");
    let mut child = bin()
        .args(["--threads", "1", "sweep", &grid, "--jobs", "1", "--out", out.to_str().unwrap()])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let runs = out.join("runs.jsonl");
    let started = std::time::Instant::now();
    while std::fs::read_to_string(&runs).map_or(0, |t| t.lines().count()) < 2 {
        assert!(started.elapsed().as_secs() < 120, "no run finished in 2 min");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = rows(&out).len();
    assert!((2..12).contains(&before), "{before} runs before the kill");
    // A line cut by the kill (as a crash in the middle of a write leaves it).
    let mut text = std::fs::read_to_string(&runs).unwrap();
    text.push_str("{\"run_id\":\"0123");
    std::fs::write(&runs, text).unwrap();
    let refused = run(&["sweep", &grid, "--out", out.to_str().unwrap()]);
    assert_bad_input(&refused, "--resume");
    let o = run(&["sweep", &grid, "--resume", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains(&format!("{} run now (0 failed), {before} already done", 12 - before)), "{stdout}");
    let mut ids: Vec<String> = rows(&out).iter().map(|r| r["run_id"].as_str().unwrap().to_string()).collect();
    assert_eq!(ids.len(), 12, "every run once");
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 12, "no run twice");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn shards_are_disjoint_cover_the_grid_and_collect_into_one_sweep() {
    let dir = tmp("sweep-shards");
    let grid = write_grid(&dir, GRID);
    let whole = dir.join("whole");
    assert!(run(&["sweep", &grid, "--out", whole.to_str().unwrap()]).status.success());
    let mut shard_dirs = Vec::new();
    let mut seen = Vec::new();
    for i in 1..=4 {
        let d = dir.join(format!("shard{i}"));
        let o = run(&["sweep", &grid, "--shard", &format!("{i}/4"), "--out", d.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        seen.extend(rows(&d).iter().map(|r| r["index"].as_u64().unwrap()));
        shard_dirs.push(d.display().to_string());
    }
    seen.sort();
    assert_eq!(seen, (0..6).collect::<Vec<u64>>(), "each point in exactly one shard");
    let merged = dir.join("merged");
    let mut args = vec!["sweep".to_string(), grid.clone(), "--out".into(), merged.display().to_string()];
    args.push("--collect".into());
    args.extend(shard_dirs);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = run(&args);
    assert!(String::from_utf8_lossy(&o.stdout).contains("collected 6 of 6 runs (0 failed, 0 missing)"));
    // runs.jsonl is in the order runs finished; the collected file in plan order.
    let strip = |rows: Vec<Value>| -> Vec<Value> {
        let mut rows: Vec<Value> = rows.into_iter().map(numbers).collect();
        rows.sort_by_key(|r| r["index"].as_u64());
        rows
    };
    assert_eq!(strip(rows(&merged)), strip(rows(&whole)), "the collected sweep is the one-process sweep");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_grids_are_refused_before_any_run() {
    let dir = tmp("sweep-bad");
    let out = dir.join("out");
    for (text, needle) in [
        ("[grid]\n\"demos.n\" = [3, 0]\n", "point 1 (demos.n=0)"),
        ("[grid]\n\"control.pd_gain\" = [1.0]\n", "control.pd_gain"),
        ("[grid]\nseed = [1, 1]\n", "the same run as point 0"),
        ("[set]\nseed = [1\n", "grid"),
        ("base = \"missing.toml\"\n", "missing.toml"),
    ] {
        let grid = write_grid(&dir, text);
        assert_bad_input(&run(&["sweep", &grid, "--out", out.to_str().unwrap()]), needle);
        assert!(!out.exists(), "{text}: a refused sweep creates no directory");
    }
    let grid = write_grid(&dir, GRID);
    let o = run(&["sweep", &grid, "--shard", "5/4"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("expected I/N with 1 <= I <= N"));
    assert_bad_input(&run(&["sweep", &grid, "--retry-failed", "--out", out.to_str().unwrap()]), "--resume");
    assert_bad_input(&run(&["sweep", &grid, "--jobs", "0"]), "--jobs");
    let o = run(&["sweep", &grid, "--dry-run", "--shard", "2/4"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("6 runs, 2 in shard 2/4"), "{stdout}");
    // The time estimate of the shard's runs (src/estimate.rs), before anything runs.
    assert!(stdout.contains(" in all on ") && stdout.contains("rough estimate"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_that_fails_is_an_error_row_and_the_sweep_goes_on() {
    let dir = tmp("sweep-error");
    // One demonstration validates (a ProMP file could supply Σ_w) but cannot be fitted.
    let grid = write_grid(&dir, &GRID.replace("[3, 4]", "[1, 3]").replace("[1, 2, 3]", "[1]"));
    let out = dir.join("out");
    let o = run(&["sweep", &grid, "--out", out.to_str().unwrap()]);
    // Exit 3: the outputs are written, one run failed (a scheduler tells it from a bad input).
    assert_eq!(o.status.code(), Some(3), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("error: 1 of 2 runs failed, 0 missing; the outputs are written"), "{stderr}");
    let mut rows = rows(&out);
    rows.sort_by_key(|r| r["index"].as_u64());
    assert_eq!((rows[0]["status"].as_str(), rows[1]["status"].as_str()), (Some("error"), Some("ok")));
    assert!(rows[0]["error"].as_str().unwrap().contains("at least 2 demonstrations"), "{}", rows[0]["error"]);
    assert!(rows[0]["summary"].is_null());
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert!(csv.lines().nth(1).unwrap().starts_with("0,") && csv.contains("at least 2 demonstrations"));
    // --retry-failed runs it again (and it fails again: an input error is not transient).
    let o = run(&["sweep", &grid, "--resume", "--retry-failed", "--out", out.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("1 run now (1 failed), 1 already done"));
    assert_eq!(o.status.code(), Some(3));
    // A resume with nothing to run still reports the directory's state; --allow-failures: 0.
    assert_eq!(run(&["sweep", &grid, "--resume", "--out", out.to_str().unwrap()]).status.code(), Some(3));
    let o = run(&["sweep", &grid, "--resume", "--allow-failures", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("warning: 1 of 2 runs failed"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--collect` is a writer like any other: refused where a sweep is running, refused where
/// the output holds runs unless `--force`, which merges by run id and keeps rows of other
/// grids; missing points exit 3. Nothing is ever replaced silently.
#[test]
fn collect_never_replaces_a_log() {
    let dir = tmp("sweep-collect");
    let grid = write_grid(&dir, GRID);
    let other = dir.join("other.toml");
    std::fs::write(&other, GRID.replace("[1, 2, 3]", "[7]")).unwrap();
    let other = other.display().to_string();
    let (s1, s2, out) = (dir.join("s1"), dir.join("s2"), dir.join("out"));
    let (s1s, s2s, outs) = (s1.to_str().unwrap(), s2.to_str().unwrap(), out.to_str().unwrap());
    assert!(run(&["sweep", &grid, "--shard", "1/2", "--out", s1s]).status.success());
    assert!(run(&["sweep", &grid, "--shard", "2/2", "--out", s2s]).status.success());
    // The output holds a finished sweep of another grid (2 runs).
    assert!(run(&["sweep", &other, "--out", outs]).status.success());
    let before = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    let o = run(&["sweep", &grid, "--collect", s1s, "--out", outs]);
    assert_bad_input(&o, "already holds 2 runs: --force merges");
    assert_eq!(std::fs::read_to_string(out.join("runs.jsonl")).unwrap(), before, "untouched");
    // Half the grid, merged: 3 of 6 points, exit 3, the other grid's rows kept.
    let o = run(&["sweep", &grid, "--collect", s1s, "--force", "--out", outs]);
    assert_eq!(o.status.code(), Some(3), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("0 of 6 runs failed, 3 missing"));
    assert_eq!(rows(&out).len(), 3 + 2);
    // The rest: complete, exit 0, every run id once, the other grid's last.
    let o = run(&["sweep", &grid, "--collect", s2s, "--force", "--out", outs]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let all = rows(&out);
    let mut ids: Vec<&str> = all.iter().map(|r| r["run_id"].as_str().unwrap()).collect();
    assert_eq!(all.len(), 6 + 2);
    assert!(before.lines().all(|l| all.contains(&serde_json::from_str(l).unwrap())), "the other grid's rows kept");
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 8, "each run id once");
    // A directory a sweep is writing: its lock refuses the collect, and the sweep's rows stay.
    let busy = dir.join("busy");
    let slow = dir.join("slow.toml");
    std::fs::write(&slow, GRID.replace("\"rollouts.n\" = 20", "\"rollouts.n\" = 5000")).unwrap();
    let slow = slow.display().to_string();
    let mut child = bin()
        .args(["sweep", &slow, "--threads", "1", "--out", busy.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !busy.join("runs.jsonl").exists() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = run(&["sweep", &slow, "--collect", s1s, "--force", "--out", busy.to_str().unwrap()]);
    assert_bad_input(&o, "is being written by another sweep");
    assert!(child.wait().unwrap().success());
    assert_eq!(rows(&busy).len(), 6, "the running sweep's rows are all there");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_example_grids_plan() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/sweeps");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let o = run(&["sweep", path.to_str().unwrap(), "--dry-run"]);
        assert!(o.status.success(), "{}: {}", path.display(), String::from_utf8_lossy(&o.stderr));
        n += 1;
    }
    assert!(n >= 1);
}
