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
