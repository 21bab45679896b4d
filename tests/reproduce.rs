//! `promp-rollout reproduce --quick` end to end (the CI smoke run of chapter 4): every
//! experiment runs under both controllers and writes its figure, report.md and report.json
//! cover them all.

use promp_rollout::reproduce::EXPERIMENTS;
use serde_json::Value;
use std::process::Command;

#[test]
fn quick_reproduction_runs_every_experiment_and_draws_every_figure() {
    let dir = std::env::temp_dir().join(format!("promp-reproduce-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_promp-rollout"))
        .args(["reproduce", "--quick", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "reproduce --quick failed: {stderr}");
    // Progress: one line per (preset, seed).
    assert!(stderr.lines().filter(|l| l.contains("seed")).count() >= EXPERIMENTS.len(), "{stderr}");
    // The time estimate comes before the first run.
    let lines: Vec<&str> = stderr.lines().collect();
    let estimate = lines.iter().position(|l| l.starts_with("reproduce: about ") && l.contains(" threads"));
    let first_run = lines.iter().position(|l| l.starts_with("[  1/"));
    assert!(estimate.is_some() && estimate < first_run, "{stderr}");

    let report: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let experiments = report["experiments"].as_array().unwrap();
    assert_eq!(experiments.len(), EXPERIMENTS.len());
    for (e, want) in experiments.iter().zip(EXPERIMENTS) {
        assert_eq!(e["id"], want.id);
        assert!(["yes", "partly", "no"].contains(&e["matches"].as_str().unwrap()), "{}", e["id"]);
        assert!(md.contains(&format!("## {}:", want.id)), "report.md lacks {}", want.id);
        let variants = e["variants"].as_array().unwrap();
        assert_eq!(variants.len(), want.variants.len());
        for v in variants {
            let arms = v["arms"].as_array().unwrap();
            assert_eq!(arms.iter().map(|a| a["arm"].as_str().unwrap()).collect::<Vec<_>>(), ["thesis", "best"]);
            for a in arms {
                let seeds = a["seeds"].as_array().unwrap();
                assert!(!seeds.is_empty(), "{} {} ran nothing", e["id"], v["preset"]);
                for s in seeds {
                    assert_eq!(s["rollouts"], 100, "{} {}", e["id"], v["preset"]);
                }
                if matches!(want.figure, promp_rollout::reproduce::FigureKind::Distribution) {
                    continue;
                }
                // Learning curves: one point per online batch (one rollout each).
                assert_eq!(a["curve"]["points"].as_array().map(|p| p.len()), Some(100), "{}", e["id"]);
            }
        }
        let svg = std::fs::read_to_string(dir.join(format!("{}.svg", want.id))).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{}.svg", want.id);
        assert!(svg.contains("polygon") || svg.contains("<path"), "{}.svg draws no band", want.id);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `v` without wall and run times (the only things a machine's load changes).
fn without_walls(mut v: Value) -> Value {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(m) => {
                m.retain(|k, _| !k.ends_with("wall_seconds") && k != "run_seconds");
                m.values_mut().for_each(strip);
            }
            Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut v);
    v
}

fn reproduce(dir: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_promp-rollout"))
        .args(["reproduce", "--quick", "--only", "fig4.2,fig4.3", "--out"])
        .arg(dir)
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{extra:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// The report of one machine, of shards collected, and of a resumed run are one report.
#[test]
fn shards_collected_and_a_resumed_run_write_the_same_report() {
    let root = std::env::temp_dir().join(format!("promp-reproduce-shards-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let one = root.join("one");
    reproduce(&one, &[]);
    let (a, b, merged) = (root.join("a"), root.join("b"), root.join("merged"));
    reproduce(&a, &["--shard", "1/2"]);
    reproduce(&b, &["--shard", "2/2"]);
    assert!(!a.join("report.md").exists(), "a shard writes no report");
    let (a_s, b_s) = (a.display().to_string(), b.display().to_string());
    reproduce(&merged, &["--collect", &a_s, &b_s]);
    // One shard alone lacks the other's pairs: named, nothing written.
    let partial = root.join("partial");
    let lacking = Command::new(env!("CARGO_BIN_EXE_promp-rollout"))
        .args(["reproduce", "--quick", "--only", "fig4.2,fig4.3", "--collect", &a_s, "--out"])
        .arg(&partial)
        .output()
        .unwrap();
    assert_eq!(lacking.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&lacking.stderr).contains("no collected directory holds this run"));
    assert!(!partial.join("report.json").exists());
    let json = |d: &std::path::Path| -> Value {
        without_walls(serde_json::from_str(&std::fs::read_to_string(d.join("report.json")).unwrap()).unwrap())
    };
    assert_eq!(json(&merged), json(&one), "shards collected: the one-machine report");
    for e in ["fig4.2", "fig4.3"] {
        let svg = |d: &std::path::Path| std::fs::read_to_string(d.join(format!("{e}.svg"))).unwrap();
        assert_eq!(svg(&merged), svg(&one), "{e}.svg");
    }
    // Without --resume the checkpoints are not overwritten; with it nothing runs again.
    let refused = Command::new(env!("CARGO_BIN_EXE_promp-rollout"))
        .args(["reproduce", "--quick", "--only", "fig4.2,fig4.3", "--out"])
        .arg(&one)
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--resume"));
    let resumed = reproduce(&one, &["--resume"]);
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert_eq!(stderr.lines().filter(|l| l.contains("from runs.jsonl")).count(), 3, "{stderr}");
    assert_eq!(json(&one), json(&merged));
    let _ = std::fs::remove_dir_all(&root);
}

/// What a remote worker does: one pair by index, its line appended by the caller, then the
/// report of the lines, as `--collect` writes it.
#[test]
fn pairs_run_one_by_one_collect_into_the_report() {
    use promp_rollout::reproduce::{Checkpoints, Options, Part, pairs, reproduce_part, run_pair};
    let mut options = Options::quick();
    options.only = vec!["fig4.2".into()];
    let specs = pairs(&options).unwrap();
    assert_eq!(specs.len(), 1);
    assert_eq!((specs[0].preset, specs[0].seed, specs[0].experiment), ("fig4.2-linear", 1, "fig4.2"));
    let line = run_pair(&options, 0, &promp_rollout::eval::Silent).unwrap();
    assert!(line.ends_with('\n') && line.matches('\n').count() == 1);
    let row: Value = serde_json::from_str(&line).unwrap();
    assert_eq!(row["key"], specs[0].key.as_str());
    let dir = std::env::temp_dir().join(format!("promp-reproduce-pairs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("runs.jsonl"), &line).unwrap();
    let collected = Checkpoints::read(std::slice::from_ref(&dir)).unwrap();
    let report =
        reproduce_part(&options, collected, Part::Collected, &|_| {}, &promp_rollout::eval::Silent).unwrap().unwrap();
    assert_eq!(report.experiments.len(), 1);
    let direct = promp_rollout::reproduce::reproduce(&options, &|_| {}).unwrap();
    assert_eq!(
        without_walls(serde_json::from_str(&report.json().unwrap()).unwrap()),
        without_walls(serde_json::from_str(&direct.json().unwrap()).unwrap())
    );
    assert!(run_pair(&options, 1, &promp_rollout::eval::Silent).is_err(), "no second pair");
    let _ = std::fs::remove_dir_all(&dir);
}
