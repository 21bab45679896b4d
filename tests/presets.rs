//! Regression guard: every thesis preset (`configs/fig*.toml`), the default, and the thesis'
//! controller under the discrete law and with the analytic model give exactly the numbers
//! recorded in `tests/data/preset_metrics.json` (seed 1, 200 rollouts, CPU f64).
//!
//! The recorded numbers were re-recorded when the demonstrations gained torque noise and the
//! verdict its calibrated test (CHANGELOG.md, 2026-12-18), and when the chain dynamics took
//! their own `sin_cos` (`src/trig.rs`, CHANGELOG.md, 2026-12-22); a refactoring must leave
//! them bit for bit unchanged. A change that is *meant* to
//! move them rewrites the file with `PROMP_BLESS=1 cargo test --release --test presets` and
//! says why in its commit.

use promp_rollout::config::{Config, ModelKind, SystemKind};
use promp_rollout::control::LawKind;
use promp_rollout::eval::{Engines, Silent};
use promp_rollout::tasks::run;
use serde_json::{Map, Value};
use std::path::Path;

const RECORD: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/preset_metrics.json");
const RUN_KEYS: [&str; 12] = [
    "dist_error",
    "p_value",
    "corr_error",
    "dist_error_max",
    "diverged_fraction",
    "rollouts",
    "diverged",
    "pd_share",
    "clipped",
    "pred_err_ydot",
    "pred_err_B",
    "pred_err_h",
];
const TOP_KEYS: [&str; 9] = [
    "reproduces",
    "reproduces_reason",
    "reference_reproduces",
    "reference_reproduces_reason",
    "reproduces_thesis",
    "reproduces_thesis_reason",
    "clip_limits",
    "sigma_s_clamped_steps",
    "sigma_s_most_negative_eig",
];

/// Every recorded case: its name and configuration.
fn cases() -> Vec<(String, Config)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("fig"))
        .collect();
    files.sort();
    // The GP presets (a hyperparameter search of 36 s and 3 min on two cores) are covered by
    // tests/gp.rs and by `reproduce --quick` in tests/reproduce.rs.
    let mut out: Vec<(String, Config)> = files
        .iter()
        .map(|p| (p.file_stem().unwrap().to_string_lossy().into_owned(), Config::from_file(p).unwrap()))
        .filter(|(_, c)| c.model.kind != ModelKind::Gp)
        .collect();
    out.push(("default".into(), Config::embedded()));
    // The thesis' controller (fig4.5's), under the discrete law and with the analytic model.
    let thesis = Config::from_file(&dir.join("fig4.5-double-pendulum-pd-clip.toml")).unwrap();
    let mut discrete = thesis.clone();
    discrete.control.law = LawKind::Discrete;
    out.push(("default-discrete".into(), discrete.clone()));
    let mut online = discrete;
    online.rollouts.online = true;
    online.rollouts.n = 40;
    out.push(("default-discrete-online".into(), online));
    for system in [SystemKind::Linear, SystemKind::Pendulum, SystemKind::DoublePendulum, SystemKind::QuadPendulum] {
        for law in [LawKind::Continuous, LawKind::Discrete] {
            let mut c = thesis.clone();
            c.system.kind = system;
            c.model.kind = ModelKind::Analytic;
            c.control.law = law;
            let name = format!(
                "analytic-{}-{}",
                system.name(),
                if law == LawKind::Discrete { "discrete" } else { "continuous" }
            );
            out.push((name, c));
        }
    }
    out
}

fn pick(v: &Value, keys: &[&str]) -> Value {
    Value::Object(keys.iter().map(|k| (k.to_string(), v[*k].clone())).collect::<Map<_, _>>())
}

/// The recorded part of one run's summary.
fn measured(c: &Config) -> Value {
    let ev = run(c, Engines::Configured, &Silent).unwrap();
    let s = serde_json::to_value(ev.summary()).unwrap();
    let mut out = Map::new();
    out.insert("main".into(), pick(&s, &RUN_KEYS));
    out.insert("baseline".into(), pick(&s["baseline"], &RUN_KEYS));
    out.insert("reference".into(), pick(&s["reference"], &RUN_KEYS));
    for k in TOP_KEYS {
        out.insert(k.into(), s[k].clone());
    }
    Value::Object(out)
}

/// `v` with every object's keys in sorted order (the record file's layout).
fn sorted_keys(v: Value) -> Value {
    match v {
        Value::Object(m) => {
            let mut entries: Vec<(String, Value)> = m.into_iter().collect();
            entries.sort_by(|a, b| a.0.cmp(&b.0));
            Value::Object(entries.into_iter().map(|(k, v)| (k, sorted_keys(v))).collect())
        }
        other => other,
    }
}

#[test]
fn presets_give_the_recorded_numbers() {
    let got: Map<String, Value> = cases().iter().map(|(name, c)| (name.clone(), measured(c))).collect();
    if std::env::var("PROMP_BLESS").as_deref() == Ok("1") {
        // Keys sorted at every level, so a re-recording's diff shows only the numbers.
        let sorted = sorted_keys(Value::Object(got));
        std::fs::write(RECORD, serde_json::to_string_pretty(&sorted).unwrap() + "\n").unwrap();
        return;
    }
    let want: Map<String, Value> = serde_json::from_str(&std::fs::read_to_string(RECORD).unwrap()).unwrap();
    let mut differ = Vec::new();
    for (name, w) in &want {
        match got.get(name) {
            Some(g) if g == w => {}
            Some(g) => differ.push(format!("{name}:\n  recorded {w}\n  measured {g}")),
            None => differ.push(format!("{name}: recorded but no longer run")),
        }
    }
    assert_eq!(got.len(), want.len(), "cases run vs recorded");
    assert!(differ.is_empty(), "{} of {} cases differ:\n{}", differ.len(), want.len(), differ.join("\n"));
}
