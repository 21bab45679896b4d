use promp_rollout::system::*;
fn main() {
    for n in [1usize, 2, 4] {
        let (m, l) = if n == 1 { (0.2, 0.5) } else { (1.0, 1.0) };
        let c = Chain::new(vec![Link { mass: m, length: l, damping: 0.0 }; n], 9.81);
        let t = c.terms(&vec![0.0; 2 * n]);
        let mm = nalgebra::DMatrix::from_fn(n, n, |i, j| t.mass[i][j]);
        let diag = nalgebra::DMatrix::from_diagonal(&mm.diagonal());
        let ev = (mm.clone().try_inverse().unwrap() * &diag).complex_eigenvalues();
        let minv = mm.clone().try_inverse().unwrap();
        println!(
            "{n} links: diag M(0) {:?}; eig(M^-1 diag M) {:?}; max eig M^-1 {:?}",
            mm.diagonal().as_slice(),
            ev.iter().map(|c| c.re).collect::<Vec<_>>(),
            minv.symmetric_eigenvalues().max()
        );
    }
}
