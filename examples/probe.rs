use promp_rollout::{config::Config, control::TimeTerms, eval};
fn main() {
    let mut c = Config::embedded();
    c.system.kind = promp_rollout::config::SystemKind::Pendulum;
    let sys = c.build_system();
    let demos = eval::generate_demos(&c, &sys);
    let p = eval::fit_promp(&c, &demos).unwrap();
    let t = TimeTerms::new(&p, 301, 0.01).unwrap();
    let n = t.n;
    for k in (0..300).step_by(20) {
        let g = nalgebra::DMatrix::from_row_slice(n, n, &t.gain[k * n * n..(k + 1) * n * n]);
        let ev = g.clone().complex_eigenvalues();
        let cov = p.state_cov(k as f64 * 0.01);
        println!(
            "k={k:3} G={:?} eig={:?} std={:?}",
            g.as_slice(),
            ev.as_slice(),
            cov.diagonal().map(|x| x.sqrt()).as_slice()
        );
    }
}
