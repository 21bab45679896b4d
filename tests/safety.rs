//! Safe for a lab (issue 22): outputs never destroy data (devices, links, inputs), `-` is
//! stdin and stdout, and degenerate inputs are refused with one line and exit code 2.

mod common;

use common::{assert_bad_input, bin, run, tmp};

#[test]
fn outputs_never_replace_a_device_a_link_or_an_input() {
    let dir = tmp("safety-out");
    let fast = ["batch-eval", "--system", "linear", "--model", "analytic", "--rollouts", "10"];
    let demos = dir.join("d.csv");
    let d = demos.to_str().unwrap();
    assert!(run(&["demos", "--system", "pendulum", "--n", "2", "--out", d]).status.success());
    let before = std::fs::read(&demos).unwrap();
    assert_bad_input(&run(&["fit", "--demos", d, "--out", d]), "would overwrite the input");
    let link = dir.join("link.csv");
    std::os::unix::fs::symlink(&demos, &link).unwrap();
    assert_bad_input(&run(&["fit", "--demos", d, "--out", link.to_str().unwrap()]), "would overwrite the input");
    assert_eq!(std::fs::read(&demos).unwrap(), before, "the demonstrations are untouched");
    let (json_link, json) = (dir.join("p-link.json"), dir.join("p.json"));
    std::os::unix::fs::symlink("p.json", &json_link).unwrap(); // dangling until written through
    assert!(run(&["fit", "--demos", d, "--out", json_link.to_str().unwrap()]).status.success());
    assert!(std::fs::symlink_metadata(&json_link).unwrap().file_type().is_symlink(), "the link stays a link");
    let by_file = std::fs::read_to_string(&json).unwrap();
    let stdout = bin().args(["fit", "--demos", "-", "--out", "-"]).stdin(std::fs::File::open(&demos).unwrap()).output();
    assert_eq!(String::from_utf8(stdout.unwrap().stdout).unwrap(), by_file, "stdin to stdout, the same JSON");
    let devices = dir.join("dev");
    std::fs::create_dir_all(&devices).unwrap();
    std::os::unix::fs::symlink("/dev/null", devices.join("summary.json")).unwrap();
    assert_bad_input(&run(&[&fast[..], &["--out", devices.to_str().unwrap()]].concat()), "not a plain file");
    assert_bad_input(&run(&["demos", "--n", "2", "--out", "/dev/null"]), "not a plain file");
    let looped = dir.join("loop");
    std::os::unix::fs::symlink(&looped, &looped).unwrap();
    assert_bad_input(&run(&["demos", "--n", "2", "--out", looped.to_str().unwrap()]), "loop");
    let ran = dir.join("ran");
    std::fs::create_dir_all(&ran).unwrap();
    std::fs::copy(&demos, ran.join("rollouts.csv")).unwrap();
    let own = ran.join("rollouts.csv");
    let args = ["--demos-file", own.to_str().unwrap(), "--out", ran.to_str().unwrap()];
    let pendulum = ["batch-eval", "--system", "pendulum", "--model", "analytic", "--rollouts", "10"];
    assert_bad_input(&run(&[&pendulum[..], &args[..]].concat()), "overwrite the input");
}

#[test]
fn degenerate_promps_are_refused() {
    let dir = tmp("safety-promp");
    let csv = dir.join("d.csv");
    let d = csv.to_str().unwrap();
    assert!(run(&["demos", "--system", "pendulum", "--n", "3", "--out", d]).status.success());
    let text = std::fs::read_to_string(&csv).unwrap();
    let one: String =
        text.lines().filter(|l| !l.starts_with("1,") && !l.starts_with("2,")).map(|l| format!("{l}\n")).collect();
    let one_csv = dir.join("one.csv");
    std::fs::write(&one_csv, one).unwrap();
    let base = ["batch-eval", "--system", "pendulum", "--model", "analytic", "--no-clip", "--rollouts", "10"];
    let out = dir.join("o");
    let o = out.to_str().unwrap();
    assert_bad_input(
        &run(&[&base[..], &["--demos-file", one_csv.to_str().unwrap(), "--out", o]].concat()),
        "at least 2 demonstrations",
    );
    assert_bad_input(&run(&["fit", "--demos", one_csv.to_str().unwrap(), "--out", "-"]), "at least 2 demonstrations");
    assert_bad_input(&run(&["fit", "--demos", d, "--basis", "400", "--out", "-"]), "use at most 301");
    let json = dir.join("p.json");
    assert!(run(&["fit", "--demos", d, "--out", json.to_str().unwrap()]).status.success());
    let fitted: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let edited = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = fitted.clone();
        edit(&mut v);
        let path = dir.join(name);
        std::fs::write(&path, v.to_string()).unwrap();
        run(&[&base[..], &["--demos-file", d, "--promp", path.to_str().unwrap(), "--out", o]].concat())
    };
    let zero = |v: &mut serde_json::Value| {
        for row in v["sigma_w"].as_array_mut().unwrap() {
            row.as_array_mut().unwrap().iter_mut().for_each(|x| *x = 0.0.into());
        }
    };
    assert_bad_input(&edited("zero.json", &zero), "Σ_w is zero");
    let negate = |v: &mut serde_json::Value| {
        for row in v["sigma_w"].as_array_mut().unwrap() {
            row.as_array_mut().unwrap().iter_mut().for_each(|x| *x = (-x.as_f64().unwrap()).into());
        }
    };
    assert_bad_input(&edited("negated.json", &negate), "negative eigenvalue");
    let asymmetric = |v: &mut serde_json::Value| v["sigma_w"][0][1] = 1.0.into();
    assert_bad_input(&edited("asymmetric.json", &asymmetric), "not symmetric");
    let centres = |v: &mut serde_json::Value| {
        v["centres"].as_array_mut().unwrap().iter_mut().for_each(|c| *c = 1.0.into());
    };
    assert_bad_input(&edited("centres.json", &centres), "centres are all equal");
    // A mean no movement has (it ran to every rollout diverged), named with its time.
    let huge = |v: &mut serde_json::Value| {
        v["mu_w"].as_array_mut().unwrap().iter_mut().for_each(|x| *x = 1e300.into());
    };
    assert_bad_input(
        &edited("huge.json", &huge),
        "its state mean or standard deviation is 1e300 at t = 0 s, beyond ±1e6",
    );
    // Σ_w of rank one and no observation noise: Σ_t is singular, and the advice is the file's
    // obs_noise (promp.obs_noise cannot override it).
    let rank_one = |v: &mut serde_json::Value| {
        let n = v["mu_w"].as_array().unwrap().len();
        let w: Vec<f64> = (0..n).map(|i| 0.01 * ((i % 7) as f64 - 3.0)).collect();
        v["sigma_w"] =
            serde_json::json!(w.iter().map(|a| w.iter().map(|b| a * b).collect::<Vec<_>>()).collect::<Vec<_>>());
        v["obs_noise"] = 0.0.into();
    };
    assert_bad_input(&edited("rank1.json", &rank_one), "set obs_noise > 0 in the file (it overrides promp.obs_noise)");
    assert!(!out.exists(), "no run created its output directory");
}

#[test]
fn huge_requests_are_refused_before_any_work() {
    let dir = tmp("safety-huge");
    let out = dir.join("r");
    let o = out.to_str().unwrap();
    for seeds in ["18446744073709551615", "1001"] {
        assert_bad_input(&run(&["reproduce", "--seeds", seeds, "--out", o]), "at most 1000");
    }
    assert!(!out.exists(), "a refused reproduce creates no directory");
}

#[test]
fn an_adapter_name_that_matches_nothing_is_an_error_not_a_panic() {
    let dir = tmp("safety-adapter");
    let out = dir.join("o");
    let args = ["batch-eval", "--backend", "gpu", "--rollouts", "10", "--out", out.to_str().unwrap()];
    let r = bin().args(args).env("WGPU_ADAPTER_NAME", "no-such-adapter-anywhere").output().unwrap();
    assert_bad_input(&r, "matches none of the adapters");
    assert!(!out.exists());
}

#[test]
fn user_csvs_keep_the_step_limit_and_may_start_with_a_bom() {
    let dir = tmp("safety-csv");
    let csv = dir.join("d.csv");
    assert!(run(&["demos", "--system", "pendulum", "--n", "2", "--out", csv.to_str().unwrap()]).status.success());
    let bom = dir.join("bom.csv");
    std::fs::write(&bom, format!("\u{feff}{}", std::fs::read_to_string(&csv).unwrap())).unwrap();
    let fitted = run(&["fit", "--demos", bom.to_str().unwrap(), "--out", "-"]);
    assert!(fitted.status.success(), "{}", String::from_utf8_lossy(&fitted.stderr));
    let mut long = String::from("demo,t,q1\n");
    for k in 0..=1_000_000 {
        long.push_str(&format!("0,{k},0\n"));
    }
    let big = dir.join("long.csv");
    std::fs::write(&big, long).unwrap();
    assert_bad_input(&run(&["fit", "--demos", big.to_str().unwrap(), "--out", "-"]), "more than the 1000000");
}

/// SIGINT or SIGTERM at any moment of a run leaves no `*.tmp`, no half-written output and no
/// directory the run created, and the exit code says the run did not complete: sent during
/// the rollouts, nothing is written; sent while the files are written (a rollouts.csv of
/// ~170 MB, caught as its first `.tmp` appears), every temporary file is removed. Should a
/// signal land after the last rename, the outputs must all be the whole new ones.
#[test]
fn an_interrupted_run_leaves_no_temporary_file() {
    let dir = tmp("safety-signal");
    let rollouts = 4000;
    for (signal, while_writing) in [("INT", false), ("INT", true), ("TERM", true)] {
        let out = dir.join(format!("{signal}-{while_writing}"));
        let n = rollouts.to_string();
        let csv = format!("output.csv_rollouts={rollouts}");
        let args = ["batch-eval", "--system", "linear", "--model", "analytic", "--no-pd", "--no-clip", "--rollouts"];
        let mut child = bin()
            .args(args)
            .args([n.as_str(), "--set", csv.as_str(), "--out", out.to_str().unwrap()])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let started = std::time::Instant::now();
        let has_tmp = |d: &std::path::Path| {
            std::fs::read_dir(d).is_ok_and(|r| r.flatten().any(|e| e.file_name().to_string_lossy().ends_with(".tmp")))
        };
        if while_writing {
            while !has_tmp(&out) {
                assert!(child.try_wait().unwrap().is_none(), "{signal}: the run ended before its files were seen");
                assert!(started.elapsed().as_secs() < 300, "{signal}: no file written in 300 s");
            }
        } else {
            std::thread::sleep(std::time::Duration::from_millis(300));
        }
        let sent = std::process::Command::new("kill").args([format!("-{signal}"), child.id().to_string()]).status();
        assert!(sent.unwrap().success(), "kill -{signal}");
        let done = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&done.stderr);
        assert_eq!(done.status.code(), Some(130), "{signal} while writing {while_writing}: {stderr}");
        assert!(stderr.contains("interrupted") && !stderr.contains("panicked"), "{stderr}");
        assert!(!has_tmp(&out), "{signal}: a .tmp is left in {}", out.display());
        let whole = out.join("summary.json").exists();
        eprintln!(
            "{signal} while writing {while_writing}: exit 130 at {:.2} s, outputs whole: {whole}",
            started.elapsed().as_secs_f64()
        );
        if whole {
            // Landed after the last rename: every output whole.
            let lines = std::fs::read_to_string(out.join("rollouts.csv")).unwrap().lines().count();
            assert_eq!(lines, 1 + rollouts * 301, "{signal}: rollouts.csv is not whole");
        } else {
            assert!(!out.exists(), "{signal}: the directory the run created is left: {}", out.display());
        }
    }
}

#[test]
fn a_dangling_or_looping_link_as_the_output_directory_is_named() {
    let dir = tmp("link-out");
    let dangling = dir.join("dangling");
    std::os::unix::fs::symlink(dir.join("nowhere/at/all"), &dangling).unwrap();
    let (a, b) = (dir.join("loop-a"), dir.join("loop-b"));
    std::os::unix::fs::symlink(&b, &a).unwrap();
    std::os::unix::fs::symlink(&a, &b).unwrap();
    for (out, needle) in [(&dangling, "a symbolic link to nothing"), (&a, "a loop of symbolic links")] {
        let o = run(&["batch-eval", "--rollouts", "10", "--out", out.to_str().unwrap()]);
        assert_bad_input(&o, needle);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
