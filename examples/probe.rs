use promp_rollout::{config::*, control::ControlSettings, engine::*, eval::Prepared, metrics::Moments};
fn main() {
    let mut c = Config::embedded();
    c.system.kind = SystemKind::QuadPendulum;
    c.model.kind = ModelKind::Analytic;
    let prep = Prepared::new(&c).unwrap();
    let d = 4;
    let steps = 300;
    let n_demos = prep.demos.demos.len() as f64;
    let torques: Vec<f64> = (0..steps)
        .flat_map(|k| (0..d).map(move |j| (k, j)))
        .map(|(k, j)| prep.demos.demos.iter().map(|demo| demo.controls[k][j]).sum::<f64>() / n_demos)
        .collect();
    let ol = ControlSettings { open_loop: Some(torques), ..prep.control.clone() };
    let setup = prep.setup(&c, &ol, false);
    let mut e = CpuEngine::<f64>::new(&prep.terms);
    let mut m = Moments::new(301, 4);
    let out = e
        .run_batch(
            &setup,
            &prep.model,
            &BatchRequest { first: 0, count: 4, record_below: 4, collect_samples: false },
            &mut m,
            &|_| {},
        )
        .unwrap();
    for t in &out.trajectories {
        println!("{:?}", &t.states[300 * 8..301 * 8]);
        println!("mid {:?}", &t.states[150 * 8..151 * 8]);
    }
}
