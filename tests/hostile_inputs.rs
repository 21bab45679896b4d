//! The fourth bad-input corpus (issue 33) through the binary: a closed or full stdout,
//! endless inputs, and careless values that must each get one line naming them, exit 2.

mod common;

use common::{assert_bad_input, bin, run, tmp};

/// Stdout is written as a file is: a reader that goes away (`| head -1`) ends the command
/// quietly with the shell's SIGPIPE code 141, a full disk (`> /dev/full`) is one error line
/// and exit 2; never a panic. `batch-eval` writes its files before its table, so those stay
/// whole.
#[test]
fn a_closed_or_full_stdout_is_not_a_panic() {
    use std::io::BufRead as _;
    for args in [
        &["simulate", "--system", "pendulum", "--state", "0.1,0", "--torque", "0", "--steps", "200000"][..],
        &["demos", "--system", "linear", "--n", "200", "--out", "-"][..],
    ] {
        let mut child =
            bin().args(args).stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
        let mut first = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut first).unwrap();
        let o = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(141), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked") && !stderr.contains("error"), "{args:?}: {stderr}");
    }
    let dir = tmp("full-stdout");
    for args in [
        &["simulate", "--system", "pendulum", "--state", "0.1,0", "--torque", "0", "--steps", "20"][..],
        &[
            "batch-eval",
            "--system",
            "linear",
            "--model",
            "analytic",
            "--rollouts",
            "10",
            "--json",
            "--out",
            dir.to_str().unwrap(),
        ][..],
        &["bench", "--system", "linear", "--rollouts", "20"][..],
    ] {
        let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
        let o = bin().args(args).stdout(full).output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.lines().last().unwrap().contains("cannot write stdout: No space left"), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every input is read with a bound (`limits::MAX_INPUT_BYTES`): an endless one is one line
/// and exit 2, not a process that grows until the kernel kills it.
#[test]
fn endless_inputs_are_refused() {
    let dir = tmp("endless");
    let out = dir.join("out");
    for flag in ["--demos-file", "--config", "--promp"] {
        let o = run(&["batch-eval", flag, "/dev/zero", "--out", out.to_str().unwrap()]);
        assert_bad_input(&o, "the most an input may be");
        assert!(!out.exists());
    }
    assert_bad_input(&run(&["sweep", "/dev/zero", "--out", out.to_str().unwrap()]), "the most an input may be");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The fourth corpus' messages: each bad input one line naming what to change, exit 2.
#[test]
fn careless_inputs_get_a_line_that_names_them() {
    let dir = tmp("corpus4");
    let out = dir.join("out");
    let o = dir.to_str().unwrap();
    // A negative number is a value, refused by its check (clap took it for a flag).
    let sim = ["simulate", "--system", "pendulum", "--state", "0.1,0", "--torque", "0", "--steps", "3"];
    assert_bad_input(&run(&[&sim[..], &["--dt", "-0.01"]].concat()), "--dt: must be a positive number, got -0.01");
    // A basis too narrow to fit, refused by fit as by batch-eval.
    let demos = dir.join("d.csv");
    assert!(run(&["demos", "--n", "5", "--out", demos.to_str().unwrap()]).status.success());
    let promp = dir.join("p.json");
    let fit = ["fit", "--demos", demos.to_str().unwrap(), "--out", promp.to_str().unwrap()];
    assert_bad_input(&run(&[&fit[..], &["--width", "1e-300"]].concat()), "too narrow");
    assert!(!promp.exists());
    // A ProMP file with a byte-order mark is read like one without.
    assert!(run(&fit).status.success());
    let text = std::fs::read_to_string(&promp).unwrap();
    std::fs::write(&promp, format!("\u{feff}{text}")).unwrap();
    let eval = ["batch-eval", "--promp", promp.to_str().unwrap(), "--model", "analytic", "--rollouts", "10"];
    let ok = run(&[&eval[..], &["--out", out.to_str().unwrap()]].concat());
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    // Stdin cannot feed two inputs.
    let o2 = run(&["batch-eval", "--demos-file", "-", "--promp", "-", "--out", o]);
    assert_bad_input(&o2, "stdin is used twice");
    // A seed beyond TOML's integers is named as a number.
    assert_bad_input(
        &run(&["batch-eval", "--set", "seed=18446744073709551615", "--out", o]),
        "beyond TOML's whole numbers",
    );
    // An unknown WGPU_BACKEND is named.
    let mut gpu = bin();
    gpu.args(["batch-eval", "--backend", "gpu", "--system", "linear", "--model", "analytic", "--out", o]);
    assert_bad_input(&gpu.env("WGPU_BACKEND", "bogus").output().unwrap(), "WGPU_BACKEND=\"bogus\" names no backend");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Values no movement has are named where they are, not blamed on too little variation: a
/// 1e300 in a CSV (its line and column), a torque noise of 1e300 (its key). The ProMP-file
/// cases (a mean of 1e300, a singular Σ_t with `obs_noise` 0) are in `safety.rs` beside the
/// other degenerate ProMP files.
#[test]
fn huge_values_are_named_where_they_are() {
    let dir = tmp("huge");
    let out = dir.join("out");
    let fast = ["batch-eval", "--system", "linear", "--model", "analytic", "--rollouts", "10", "--out"];
    let fast = [&fast[..], &[out.to_str().unwrap()]].concat();
    let demos = dir.join("d.csv");
    assert!(run(&["demos", "--system", "linear", "--n", "5", "--out", demos.to_str().unwrap()]).status.success());
    let text = std::fs::read_to_string(&demos).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut fields: Vec<&str> = lines[7].split(',').collect();
    fields[2] = "1e300";
    lines[7] = fields.join(",");
    let big = dir.join("big.csv");
    std::fs::write(&big, lines.join("\n") + "\n").unwrap();
    let o = run(&[&fast[..], &["--demos-file", big.to_str().unwrap()]].concat());
    assert_bad_input(&o, "CSV line 8, column q1: 1e300 is beyond ±1e6");
    assert_bad_input(&run(&[&fast[..], &["--set", "demos.torque_noise=1e300"]].concat()), "demos.torque_noise: 1e300");
    assert!(!out.exists(), "nothing written");
    let _ = std::fs::remove_dir_all(&dir);
}
