//! The GP against scikit-learn (`tests/data/gp_reference.json`, written by
//! `benches/gp_reference.py fixture`) and the LML gradient against finite differences.

use serde::Deserialize;

use super::hyper::{GpHyper, log_marginal_likelihood};
use super::{GpConfig, GpRegression, Standardisation};
use crate::rng::{PhiloxRng, TestRng};

#[derive(Deserialize)]
struct Fixture {
    dim: usize,
    x: Vec<Vec<f64>>,
    y: Vec<f64>,
    queries: Vec<Vec<f64>>,
    sklearn: Reference,
}

#[derive(Deserialize)]
struct Reference {
    length_scales: Vec<f64>,
    signal_sd: f64,
    noise_sd: f64,
    lml: f64,
    mean: Vec<f64>,
    std_with_noise: Vec<f64>,
    truth: Vec<f64>,
}

fn fixture() -> Fixture {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/gp_reference.json");
    let text = std::fs::read_to_string(path).expect("fixture present");
    serde_json::from_str(&text).expect("fixture parses")
}

fn flat(rows: &[Vec<f64>]) -> Vec<f64> {
    rows.iter().flatten().copied().collect()
}

fn sklearn_hyper(r: &Reference) -> GpHyper {
    GpHyper { length_scales: r.length_scales.clone(), signal_sd: r.signal_sd, noise_sd: r.noise_sd }
}

/// At scikit-learn's hyperparameters the two implementations compute the same numbers: LML to
/// 1e-9 relative, mean and sd to 1e-9 of the target's sd (both are one Cholesky solve in f64;
/// the only differences are summation order and the ddof-0 standardisation's rounding).
#[test]
fn same_hyperparameters_give_sklearns_lml_and_predictions() {
    let f = fixture();
    let (x, r) = (flat(&f.x), &f.sklearn);
    let std = Standardisation::of(&x, &f.y, f.dim);
    let gp = GpRegression::condition(&x, &f.y, f.dim, std.clone(), sklearn_hyper(r)).unwrap();
    let lml = gp.log_marginal_likelihood();
    assert!((lml - r.lml).abs() < 1e-9 * r.lml.abs(), "lml {lml} vs sklearn {}", r.lml);
    let noise = (std.y_scale * r.noise_sd).powi(2);
    for (k, q) in f.queries.iter().enumerate() {
        let (mean, var) = gp.predict_with_variance(q);
        assert!((mean - r.mean[k]).abs() < 1e-9 * std.y_scale, "query {k}: mean {mean} vs {}", r.mean[k]);
        assert_eq!(gp.predict(q), mean);
        let sd = (var + noise).sqrt();
        assert!((sd - r.std_with_noise[k]).abs() < 1e-9 * std.y_scale, "query {k}: sd {sd} vs {}", r.std_with_noise[k]);
    }
}

/// Our own search reaches scikit-learn's optimum (best of 11 starts) with 3 starts: LML at
/// least sklearn's − 1e-3 relative. The optimum is interior but flat along the large length
/// scales of the near-linear inputs (ℓ ≈ 76 and 137, where the kernel is ~quadratic over the
/// data), so where the two optimisers stop may differ along it; the predictions may not: the
/// means must agree to 1e-3 of the predictive sd (~0.011 N·m, the scale on which two fits are
/// indistinguishable; measured 6e-6, the margin allows another stopping point on the flat
/// optimum), and lie within 3 sd of the noise-free truth.
#[test]
fn search_reaches_sklearns_optimum() {
    let f = fixture();
    let (x, r) = (flat(&f.x), &f.sklearn);
    let (gp, fit) = GpRegression::fit(&x, &f.y, f.dim, &GpConfig::default(), &mut PhiloxRng::new(3)).unwrap();
    let lml = gp.log_marginal_likelihood();
    eprintln!("rust lml {lml:.9} ({} evaluations), sklearn {:.9}; {:?}", fit.evaluations, r.lml, gp.hyper());
    assert!(lml >= r.lml - 1e-3 * r.lml.abs(), "lml {lml} below sklearn's {}", r.lml);
    assert!((fit.lml - lml).abs() < 1e-9 * lml.abs(), "the search's LML is the conditioned GP's (same data here)");
    let mut worst = 0.0f64;
    for (k, q) in f.queries.iter().enumerate() {
        let (mean, var) = gp.predict_with_variance(q);
        let sd = var.sqrt();
        worst = worst.max((mean - r.mean[k]).abs() / r.std_with_noise[k]);
        assert!((mean - r.mean[k]).abs() < 1e-3 * r.std_with_noise[k], "query {k}: {mean} vs sklearn {}", r.mean[k]);
        let noise_sd = gp.standardisation().y_scale * gp.hyper().noise_sd;
        assert!((mean - r.truth[k]).abs() < 3.0 * (var + noise_sd * noise_sd).sqrt(), "query {k}: {mean} vs truth");
        assert!(sd > 0.0 && sd < r.std_with_noise[k]);
    }
    eprintln!("largest |mean − sklearn| / sd: {worst:.2e}");
}

/// Finite differences of the LML in every log-parameter, at several points (central
/// differences, step 1e-5: truncation ~1e-10 · |∂³LML|, rounding ~1e-16 · |LML| / 1e-5).
#[test]
fn lml_gradient_matches_finite_differences() {
    let mut rng = TestRng::new(9);
    let (n, d) = (60, 3);
    let x: Vec<f64> = (0..n * d).map(|_| rng.normal()).collect();
    let y: Vec<f64> = (0..n).map(|a| (x[a * d] + 0.5 * x[a * d + 1]).sin() + 0.1 * rng.normal()).collect();
    for theta in [vec![0.0, 0.0, 0.0, 0.0, -2.3], vec![-0.7, 0.4, 1.5, 0.3, -1.0], vec![1.2, -1.1, 2.0, -0.5, -4.0]] {
        let (lml, grad) = log_marginal_likelihood(&x, &y, &theta, true).unwrap();
        assert_eq!(lml, log_marginal_likelihood(&x, &y, &theta, false).unwrap().0);
        for p in 0..d + 2 {
            let h = 1e-5;
            let (mut up, mut down) = (theta.clone(), theta.clone());
            up[p] += h;
            down[p] -= h;
            let fd = (log_marginal_likelihood(&x, &y, &up, false).unwrap().0
                - log_marginal_likelihood(&x, &y, &down, false).unwrap().0)
                / (2.0 * h);
            let tol = 1e-6 * (1.0 + grad[p].abs()) + 1e-9 * lml.abs();
            assert!((fd - grad[p]).abs() < tol, "θ = {theta:?}, ∂/∂θ_{p}: analytic {} vs fd {fd}", grad[p]);
        }
    }
}

/// The LML against a direct dense evaluation with nalgebra (`ln N(y | 0, C)` from its own
/// Cholesky factor), independent of faer.
#[test]
fn lml_matches_a_direct_gaussian_density() {
    let mut rng = TestRng::new(2);
    let (n, d) = (25, 2);
    let x: Vec<f64> = (0..n * d).map(|_| rng.range(-2.0, 2.0)).collect();
    let y: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
    let theta = [0.3f64, -0.2, 0.5, -1.5];
    let (ell, sf2, sn2) = ([theta[0].exp(), theta[1].exp()], (2.0 * theta[2]).exp(), (2.0 * theta[3]).exp());
    let c = nalgebra::DMatrix::from_fn(n, n, |a, b| {
        let r: f64 = (0..d).map(|j| ((x[a * d + j] - x[b * d + j]) / ell[j]).powi(2)).sum();
        sf2 * (-0.5 * r).exp() + if a == b { sn2 } else { 0.0 }
    });
    let chol = c.clone().cholesky().unwrap();
    let yv = nalgebra::DVector::from_column_slice(&y);
    let quad = yv.dot(&chol.solve(&yv));
    let direct = -0.5 * quad - 0.5 * chol.determinant().ln() - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
    let (lml, _) = log_marginal_likelihood(&x, &y, &theta, false).unwrap();
    assert!((lml - direct).abs() < 1e-10 * direct.abs(), "{lml} vs {direct}");
}
