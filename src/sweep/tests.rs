use super::*;

fn plan(text: &str) -> Plan {
    Plan::new(Grid::from_toml_str(text, Path::new(".")).unwrap(), None).unwrap()
}

const GRID: &str = "[set]\n\"rollouts.n\" = 20\n[grid]\n\"demos.n\" = [2, 3, 5]\nseed = [1, 2, 3, 4, 5, 6, 7]\n\
                    [[zip]]\n\"control.pd\" = [true, false]\n\"control.clip\" = [true, false]\n";

#[test]
fn a_plan_resolves_every_point_onto_the_base() {
    let p = plan(GRID);
    assert_eq!(p.points.len(), 42);
    let last = &p.points[41];
    assert_eq!(show_point(&last.point), "demos.n=5 seed=7 control.pd=false control.clip=false");
    assert_eq!((last.config.demos.n, last.config.seed, last.config.control.pd), (5, 7, false));
    assert_eq!(last.config.rollouts.n, 20, "[set] reaches every point");
    let mut c = Config::embedded();
    c.set(
        &["rollouts.n=20", "demos.n=5", "seed=7", "control.pd=false", "control.clip=false"].map(|s| s.parse().unwrap()),
    )
    .unwrap();
    assert_eq!(last.config, c);
    assert_eq!(last.run_id, run_id(&c), "the id is the resolved config's, however it was written");
}

#[test]
fn shards_are_disjoint_and_cover_the_plan() {
    let p = plan(GRID);
    for n in [1, 2, 3, 5, 42, 50] {
        let mut counts = vec![0; p.points.len()];
        let mut sizes = Vec::new();
        for i in 1..=n {
            let s: Shard = format!("{i}/{n}").parse().unwrap();
            let mine: Vec<usize> = p.points.iter().filter(|q| s.contains(q.index)).map(|q| q.index).collect();
            sizes.push(mine.len());
            mine.iter().for_each(|&k| counts[k] += 1);
        }
        assert!(counts.iter().all(|&c| c == 1), "{n} shards: every point exactly once");
        assert!(sizes.iter().max().unwrap() - sizes.iter().min().unwrap() <= 1, "{n} shards are balanced");
    }
    for bad in ["0/4", "5/4", "1", "a/b", "1/0"] {
        assert!(bad.parse::<Shard>().is_err(), "{bad}");
    }
}

#[test]
fn a_planned_point_travels_as_json() {
    let p = plan(GRID);
    let q = &p.points[17];
    let back = Planned::from_json(&q.to_json()).unwrap();
    assert_eq!((back.index, &back.run_id, &back.point, &back.config), (q.index, &q.run_id, &q.point, &q.config));
    let forged = q.to_json().replace(&q.run_id, "0000000000000000");
    assert!(Planned::from_json(&forged).unwrap_err().to_string().contains("different versions"));
}

#[test]
fn resume_skips_what_the_log_holds_and_retries_failures_on_request() {
    let dir = std::env::temp_dir().join(format!("promp-sweep-todo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let p = plan(GRID);
    let row = |i: usize, status| Row {
        run_id: p.points[i].run_id.clone(),
        index: i,
        point: point_json(&p.points[i].point),
        status,
        error: None,
        summary: None,
        host: "h".into(),
        version: "v".into(),
    };
    let log = RunLog::open(&dir, false).unwrap();
    for r in [row(0, Status::Ok), row(1, Status::Error), row(2, Status::Error), row(2, Status::Ok)] {
        log.append(&r).unwrap();
    }
    drop(log);
    let options = |existing, retry_failed| SweepOptions { jobs: 1, shard: None, existing, retry_failed };
    assert!(matches!(
        todo(&p, &dir, &options(Existing::Refuse, false)),
        Err(Error::Sweep(SweepError::Exists { rows: 4, .. }))
    ));
    let (t, skipped) = todo(&p, &dir, &options(Existing::Resume, false)).unwrap();
    assert_eq!((t.len(), skipped, t[0].index), (39, 3, 3));
    let (t, skipped) = todo(&p, &dir, &options(Existing::Resume, true)).unwrap();
    assert_eq!((t.len(), skipped, t[0].index), (40, 2, 1), "point 2 finished after its failure");
    let (t, _) = todo(&p, &dir, &options(Existing::Restart, false)).unwrap();
    assert_eq!(t.len(), 42);
    let shard = SweepOptions { shard: Some("1/2".parse().unwrap()), ..options(Existing::Resume, false) };
    let (t, skipped) = todo(&p, &dir, &shard).unwrap();
    assert_eq!((t.len(), skipped), (19, 2));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A key whose value is a table takes it whole, in every spelling (`--set` takes it so);
/// a section's table is still descended into.
#[test]
fn table_valued_keys_are_values() {
    for text in [
        "[set]\n\"control.pd_gains\" = { q = 50.0, qd = 5.0 }\n[grid]\nseed = [1]\n",
        "[set]\ncontrol.pd_gains = { q = 50.0, qd = 5.0 }\n[grid]\nseed = [1]\n",
        "[set.control.pd_gains]\nq = 50.0\nqd = 5.0\n[grid]\nseed = [1]\n",
        "[set]\ncontrol = { pd_gains = { q = 50.0, qd = 5.0 } }\n[grid]\nseed = [1]\n",
        "[grid]\n\"control.pd_gains\" = [{ q = 50.0, qd = 5.0 }]\n",
    ] {
        let p = plan(text);
        let gains = p.points[0].config.control.pd_gains.as_ref().unwrap_or_else(|| panic!("{text}"));
        assert_eq!(serde_json::to_value(gains).unwrap(), serde_json::json!({"q": 50.0, "qd": 5.0}), "{text}");
    }
}
