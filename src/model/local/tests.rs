//! Unit tests of the weighted model (split from `local.rs` to keep files short).

use super::*;
use crate::model::Model;
use crate::model::regression::test_config;
use crate::rng::TestRng;

/// Random samples: `y` uniform in `[-1, 1]^{2D}`, `u` uniform in `[-2, 2]^D`, `ẏ` from a
/// fixed random affine map plus a smooth nonlinearity (so local models differ) and noise.
fn random_samples(dof: usize, count: usize, seed: u64) -> Samples {
    let n = 2 * dof;
    let mut rng = TestRng::new(seed);
    let theta: Vec<f64> = (0..n * input_dim(dof)).map(|_| rng.range(-1.0, 1.0)).collect();
    let mut samples = Samples::with_capacity(dof, count);
    for _ in 0..count {
        let y: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
        let u: Vec<f64> = (0..dof).map(|_| rng.range(-2.0, 2.0)).collect();
        let mut x = vec![0.0; input_dim(dof)];
        regression_input(&y, &u, &mut x);
        let ydot: Vec<f64> = (0..n)
            .map(|r| {
                let lin: f64 = (0..x.len()).map(|k| theta[r * x.len() + k] * x[k]).sum();
                lin + (3.0 * y[0]).sin() * u[0] + 0.05 * rng.normal()
            })
            .collect();
        samples.push(&y, &u, &ydot);
    }
    samples
}

/// Brute force: all distances, sorted (ties by index), bandwidth the `(K+1)`-th distance,
/// a tricube weight for every sample.
fn brute_weights(samples: &Samples, y: &[f64], k: usize) -> (Vec<(usize, f64)>, Vec<f64>) {
    let mut d: Vec<(f64, usize)> = samples.iter().enumerate().map(|(i, s)| (distance(s.y, y), i)).collect();
    d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let bandwidth = d[k].0;
    let w_of = |dist: f64| {
        let u = dist / bandwidth;
        if u < 1.0 { (1.0 - u.powi(3)).powi(3) } else { 0.0 }
    };
    let all = samples.iter().map(|s| w_of(distance(s.y, y))).collect();
    (d[..=k].iter().map(|&(dist, i)| (i, w_of(dist))).collect(), all)
}

/// Brute force: the full weighted normal equations, solved row by row by LU.
fn brute_theta(dof: usize, samples: &Samples, w: &[f64], cfg: &RegressionConfig) -> DMatrix<f64> {
    let (n, p) = (2 * dof, input_dim(dof));
    let phi = DMatrix::from_fn(samples.len(), p, |i, j| {
        let s = samples.get(i);
        if j < n {
            s.y[j]
        } else if j < n + dof {
            s.u[j - n]
        } else {
            1.0
        }
    });
    let wm = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(w));
    let gram = phi.transpose() * &wm * &phi;
    let mut theta = DMatrix::zeros(n, p);
    for r in 0..n {
        let var = if r % 2 == 0 { cfg.qdot_prior_var } else { cfg.prior_var };
        let mut mu = nalgebra::DVector::zeros(p);
        if r % 2 == 0 {
            mu[r + 1] = 1.0;
        }
        let target = nalgebra::DVector::from_fn(samples.len(), |i, _| samples.get(i).ydot[r]);
        let a = &gram + DMatrix::identity(p, p) / var;
        let rhs = phi.transpose() * &wm * target + mu / var;
        theta.row_mut(r).tr_copy_from(&a.lu().solve(&rhs).unwrap());
    }
    theta
}

fn rel_diff(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    (a - b).norm() / b.norm().max(1e-300)
}

#[test]
fn weighted_regression_matches_brute_force() {
    for (dof, count, k, seed) in [(2, 600, 25, 1u64), (3, 500, 40, 2), (1, 300, 10, 3)] {
        let samples = random_samples(dof, count, seed);
        let cfg = test_config(k);
        let model = WeightedModel::fit(dof, &samples, &cfg).unwrap();
        let mut rng = TestRng::new(seed + 100);
        for _ in 0..5 {
            let y: Vec<f64> = (0..2 * dof).map(|_| rng.range(-0.9, 0.9)).collect();
            let (_, w) = brute_weights(&samples, &y, k);
            let reference = brute_theta(dof, &samples, &w, &cfg);
            let theta = model.theta_at(&y).unwrap();
            let err = rel_diff(&theta, &reference);
            assert!(err < 1e-9, "dof {dof}: relative difference {err}");
            // And through the engine interface: B = θ's u columns, h = A y + c.
            let mut lm = LocalModel::<f64>::new(dof);
            model.local_model(&y, &mut lm);
            let n = 2 * dof;
            for i in 0..n {
                for j in 0..dof {
                    assert!((lm.b_at(i, j) - reference[(i, n + j)]).abs() < 1e-8 * reference.norm());
                }
                let h: f64 = (0..n).map(|c| reference[(i, c)] * y[c]).sum::<f64>() + reference[(i, n + dof)];
                assert!((lm.h[i] - h).abs() < 1e-8 * reference.norm(), "h[{i}]");
            }
        }
    }
}

/// The query's two builds, for AVX2 (taken on a CPU that has it) and portable, give the
/// same bits: they run the same IEEE operations in the same order. On a CPU without AVX2
/// both are the portable build and the test checks nothing new.
#[test]
fn avx2_and_portable_queries_are_bit_identical() {
    for (dof, count, k, seed) in [(2, 1500, 100, 4u64), (1, 400, 30, 5), (4, 900, 60, 6), (8, 800, 50, 7)] {
        let samples = random_samples(dof, count, seed);
        let model = WeightedModel::fit(dof, &samples, &test_config(k)).unwrap();
        let mut rng = TestRng::new(seed + 200);
        for _ in 0..20 {
            let y: Vec<f64> = (0..2 * dof).map(|_| rng.range(-1.2, 1.2)).collect();
            let (mut a, mut b) = (Scratch::default(), Scratch::default());
            // θ and the residual sds, bit for bit.
            let bits = |m: Option<Vec<f64>>| m.map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
            dispatch!(&model.index, |t, D, N, P| {
                let q = to_array::<N>(&y);
                let flat = |(m, sd): (nalgebra::SMatrix<f64, N, P>, [f64; 8])| [m.as_slice(), &sd[..]].concat();
                let fast = model.theta::<D, N, P>(t, &q, &mut a).map(flat);
                let portable = model.theta_inline::<D, N, P>(t, &q, &mut b).map(flat);
                assert!(fast.is_some(), "dof {dof}: no solution");
                assert_eq!(bits(fast), bits(portable), "dof {dof}, y {y:?}");
            });
        }
    }
}

#[test]
fn neighbours_beyond_the_kth_get_zero_weight() {
    let (dof, k) = (2, 30);
    let samples = random_samples(dof, 800, 7);
    let model = WeightedModel::fit(dof, &samples, &test_config(k)).unwrap();
    let mut rng = TestRng::new(8);
    for _ in 0..20 {
        let y: Vec<f64> = (0..4).map(|_| rng.range(-1.2, 1.2)).collect();
        let got = model.neighbour_weights(&y);
        let (expected, all) = brute_weights(&samples, &y, k);
        assert_eq!(got.len(), k + 1);
        for (g, e) in got.iter().zip(&expected) {
            assert_eq!(g.0, e.0);
            assert!((g.1 - e.1).abs() < 1e-12);
        }
        assert!(got[..k].iter().all(|g| g.1 > 0.0));
        assert_eq!(got[k].1, 0.0);
        // Exactly K samples carry weight in the brute-force reference as well.
        assert_eq!(all.iter().filter(|&&w| w > 0.0).count(), k);
    }
}

#[test]
fn qdot_rows_stay_at_the_prior() {
    // ẏ's q rows are the velocity plus strong noise and a 10 % scale error.
    let dof = 2;
    let mut samples = random_samples(dof, 1000, 11);
    let mut rng = TestRng::new(12);
    for j in 0..samples.len() {
        let (y, _, ydot) = samples.get_mut(j);
        for i in 0..dof {
            ydot[2 * i] = 1.1 * y[2 * i + 1] + 0.3 * rng.normal();
        }
    }
    let max_dev = |cfg: &RegressionConfig| {
        let model = WeightedModel::fit(dof, &samples, cfg).unwrap();
        let mut dev = 0.0f64;
        let mut rng = TestRng::new(13);
        for _ in 0..10 {
            let y: Vec<f64> = (0..4).map(|_| rng.range(-0.8, 0.8)).collect();
            let theta = model.theta_at(&y).unwrap();
            for i in 0..dof {
                for c in 0..theta.ncols() {
                    let prior = if c == 2 * i + 1 { 1.0 } else { 0.0 };
                    dev = dev.max((theta[(2 * i, c)] - prior).abs());
                }
            }
        }
        dev
    };
    let tight = max_dev(&test_config(100));
    let loose = max_dev(&RegressionConfig { qdot_prior_var: 1e3, ..test_config(100) });
    assert!(tight < 1e-3, "prior rows moved by {tight}");
    assert!(loose > 1e-2, "without the prior the data would move them ({loose})");
}

#[test]
fn absorb_changes_only_neighbourhoods_that_see_new_samples() {
    let (dof, k) = (2, 20);
    let old = random_samples(dof, 500, 21);
    let cfg = test_config(k);
    let mut model = WeightedModel::fit(dof, &old, &cfg).unwrap();
    let near = [0.9, 0.9, 0.9, 0.9];
    let far = [-0.9, -0.9, -0.9, -0.9];
    let (theta_near, theta_far) = (model.theta_at(&near).unwrap(), model.theta_at(&far).unwrap());
    // New samples clustered at `near` with different dynamics.
    let mut rng = TestRng::new(22);
    let mut new = Samples::new(dof);
    for _ in 0..60 {
        let y: Vec<f64> = near.iter().map(|c| c + rng.range(-0.05, 0.05)).collect();
        let u = [rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)];
        new.push(&y, &u, &[y[1], 5.0 * u[0] - 3.0, y[3], -4.0 * u[1] + 2.0]);
    }
    model.absorb(&new).unwrap();
    assert_eq!(model.sample_count(), old.len() + new.len());
    assert!(model.neighbour_weights(&far).iter().all(|&(i, _)| i < old.len()));
    assert_eq!(model.theta_at(&far).unwrap(), theta_far, "far neighbourhood unchanged");
    let after = model.theta_at(&near).unwrap();
    assert!(model.neighbour_weights(&near).iter().all(|&(i, _)| i >= old.len()));
    assert!(rel_diff(&after, &theta_near) > 0.1, "near model must follow the new samples");
    // It is the brute-force answer over all samples.
    let mut all = old.clone();
    all.append(&new);
    let (_, w) = brute_weights(&all, &near, k);
    assert!(rel_diff(&after, &brute_theta(dof, &all, &w, &cfg)) < 1e-9);
    assert_every_sample_stored_once(&model, &all);
}

fn assert_every_sample_stored_once(model: &WeightedModel, all: &Samples) {
    assert_eq!(model.sample_count(), all.len());
    for (i, s) in all.iter().enumerate() {
        let first = model.neighbour_weights(s.y)[0];
        assert!(model.theta_at(s.y).is_some());
        // Distinct states: the sample itself, at distance 0, weight 1.
        assert_eq!(first, (i, 1.0), "sample {i}");
    }
    let mut seen = vec![0usize; all.len()];
    model.stored_ids().into_iter().for_each(|i| seen[i] += 1);
    assert!(seen.iter().all(|&c| c == 1), "each index exactly once");
}

/// Brute force with the module's tie rule: bandwidth = first distance above the K-th.
fn brute_tie_rule(samples: &Samples, y: &[f64], k: usize) -> Vec<(usize, f64)> {
    let mut d: Vec<(f64, usize)> = samples.iter().enumerate().map(|(i, s)| (distance(s.y, y), i)).collect();
    d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let pos = d.iter().position(|c| c.0 > d[k - 1].0).unwrap();
    d[..=pos].iter().map(|&(dist, i)| (i, tricube(dist, d[pos].0))).collect()
}

/// The model after `fit` on the first `K + 1` samples and `absorb` of the rest in chunks of
/// the given sizes (cycled).
fn grown(dof: usize, samples: &Samples, cfg: &RegressionConfig, chunks: &[usize]) -> WeightedModel {
    let first = cfg.neighbours.max(1) + 1;
    let mut m = WeightedModel::fit(dof, &samples.slice(0..first), cfg).unwrap();
    let (mut at, mut c) = (first, 0);
    while at < samples.len() {
        let end = (at + chunks[c % chunks.len()]).min(samples.len());
        m.absorb(&samples.slice(at..end)).unwrap();
        (at, c) = (end, c + 1);
    }
    m
}

#[test]
fn repeated_states_and_constant_coordinates_are_handled() {
    let (dof, k) = (2, 20);
    let cfg = test_config(k);
    let mut samples = random_samples(dof, 400, 31);
    // 150 rollouts from the same y0, and 250 states with an exactly constant coordinate
    // (q̇2 = 0): kiddo's mutable tree could not split buckets of such points.
    let y0 = vec![0.25, 0.0, -0.5, 0.0];
    let mut rng = TestRng::new(32);
    for j in 0..samples.len() {
        let (y, u, _) = samples.get_mut(j);
        if j < 150 {
            y.copy_from_slice(&y0);
        } else {
            y[3] = 0.0;
        }
        u.copy_from_slice(&[rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)]);
    }
    let fitted = WeightedModel::fit(dof, &samples, &cfg).unwrap();
    let online = grown(dof, &samples, &cfg, &[1, 7, 40]);
    for m in [&fitted, &online] {
        assert_eq!(m.sample_count(), samples.len());
        // At y0 every coincident sample (not just K+1 of them) has weight 1.
        let at = m.neighbour_weights(&y0);
        assert_eq!(at.iter().filter(|w| w.1 == 1.0).count(), 150);
        assert_eq!(at, brute_tie_rule(&samples, &y0, k));
        let mut rng = TestRng::new(33);
        for _ in 0..10 {
            let y: Vec<f64> = (0..4).map(|c| if c == 3 { 0.0 } else { rng.range(-1.0, 1.0) }).collect();
            assert_eq!(m.neighbour_weights(&y), brute_tie_rule(&samples, &y, k));
        }
        let near = [0.26, 0.0, -0.5, 0.0];
        assert_eq!(m.neighbour_weights(&near), brute_tie_rule(&samples, &near, k));
        let mut seen = vec![0usize; samples.len()];
        m.stored_ids().into_iter().for_each(|i| seen[i] += 1);
        assert!(seen.iter().all(|&c| c == 1));
        let mut lm = LocalModel::<f32>::new(dof);
        m.local_model(&[0.25f32, 0.0, -0.5, 0.0], &mut lm);
        assert!(lm.b_pinv.iter().all(|v| v.is_finite()) && lm.b_pinv.iter().any(|&v| v != 0.0));
    }
}

/// Ties everywhere: states on a coarse grid (many equal distances, also at the bandwidth)
/// with duplicates; the neighbourhood still follows the tie rule exactly.
#[test]
fn grid_states_with_ties_follow_the_tie_rule() {
    let (dof, k) = (2, 12);
    let mut samples = random_samples(dof, 500, 35);
    for j in 0..samples.len() {
        let y = samples.get_mut(j).0;
        y.iter_mut().enumerate().for_each(|(c, v)| *v = ((j * (c + 3) / 7) % 5) as f64 * 0.5);
    }
    let model = grown(dof, &samples, &test_config(k), &[60]);
    let mut rng = TestRng::new(36);
    for q in 0..30 {
        let y: Vec<f64> = (0..4)
            .map(|_| if q % 2 == 0 { (rng.range(0.0, 5.0) as usize) as f64 * 0.5 } else { rng.range(0.0, 2.0) })
            .collect();
        assert_eq!(model.neighbour_weights(&y), brute_tie_rule(&samples, &y, k), "query {q}");
    }
}

/// Online growth (recent-tree rebuilds and main rebuilds) answers exactly like a fit from
/// scratch on the same samples: the same neighbourhoods and bit-identical local models.
#[test]
fn online_growth_equals_a_fit_from_scratch() {
    for (dof, k, seed) in [(2, 25, 71u64), (1, 8, 72), (3, 30, 73)] {
        let cfg = test_config(k);
        let samples = random_samples(dof, 3000, seed);
        let first = k + 1;
        let mut online = WeightedModel::fit(dof, &samples.slice(0..first), &cfg).unwrap();
        let mut rng = TestRng::new(seed + 1);
        let (mut at, mut main_rebuilds) = (first, 0);
        for chunk in [1usize, 3, 300, 2, 17, 290, 600, 5, 1200, 400].iter().cycle() {
            if at >= samples.len() {
                break;
            }
            let end = (at + chunk).min(samples.len());
            online.absorb(&samples.slice(at..end)).unwrap();
            at = end;
            main_rebuilds += dispatch!(&online.index, |t, D, N, P| usize::from(t.recent.len() == 0));
            let scratch = WeightedModel::fit(dof, &samples.slice(0..at), &cfg).unwrap();
            for _ in 0..8 {
                let y: Vec<f64> = (0..2 * dof).map(|_| rng.range(-1.1, 1.1)).collect();
                assert_eq!(online.neighbour_weights(&y), scratch.neighbour_weights(&y));
                let (mut a, mut b) = (LocalModel::<f64>::new(dof), LocalModel::<f64>::new(dof));
                online.local_model(&y, &mut a);
                scratch.local_model(&y, &mut b);
                let bits = |m: &LocalModel<f64>| {
                    m.b.iter().chain(&m.b_pinv).chain(&m.h).map(|v| v.to_bits()).collect::<Vec<_>>()
                };
                assert_eq!(bits(&a), bits(&b), "dof {dof}, {at} samples");
            }
        }
        assert!(main_rebuilds >= 2, "the main tree was rebuilt ({main_rebuilds})");
        assert_every_sample_stored_once(&online, &samples);
    }
}

#[test]
fn fit_errors_and_degenerate_queries() {
    let samples = random_samples(2, 30, 41);
    let cfg = test_config(30);
    assert_eq!(WeightedModel::fit(2, &samples, &cfg).err(), Some(ModelError::TooFewSamples { needed: 31, have: 30 }));
    let cfg = test_config(5);
    let mut bad = samples.clone();
    bad.get_mut(4).2[0] = f64::NAN;
    assert_eq!(WeightedModel::fit(2, &bad, &cfg).err(), Some(ModelError::NonFiniteSample { index: 4 }));
    let mismatch = Some(ModelError::DimensionMismatch { got: 3, expected: 2 });
    let other_dof = random_samples(3, 30, 42);
    assert_eq!(WeightedModel::fit(2, &other_dof, &cfg).err(), mismatch);
    let mut model = WeightedModel::fit(2, &samples, &cfg).unwrap();
    assert_eq!(model.absorb(&other_dof).err(), mismatch);
    assert_eq!(model.absorb(&bad).err(), Some(ModelError::NonFiniteSample { index: 4 }));
    assert_eq!(model.sample_count(), 30, "failed absorb adds nothing");
    assert_eq!(model.absorb(&Samples::default()), Ok(()));
    assert_eq!(model.sample_count(), 30);
    assert!(model.neighbour_weights(&[f64::NAN, 0.0, 0.0, 0.0]).is_empty());
    // Through the model dispatch, which guards the state: non-finite or of the wrong length.
    let model = Model::Weighted(model);
    let mut lm = LocalModel::<f64>::new(2);
    for y in [&[f64::INFINITY, 0.0, 0.0, 0.0][..], &[0.0; 3]] {
        lm.h[0] = 1.0;
        DynamicsModel::<f64>::local_model(&model, y, &mut lm);
        assert!(lm.b.iter().chain(&lm.b_pinv).chain(&lm.h).all(|&v| v == 0.0), "{y:?}");
    }
    // All samples at one state: every weight 1 (infinite bandwidth), still a finite model.
    let mut same = samples.clone();
    (0..same.len()).for_each(|j| same.get_mut(j).0.copy_from_slice(&[0.1, 0.2, 0.3, 0.4]));
    let model = WeightedModel::fit(2, &same, &cfg).unwrap();
    assert!(model.neighbour_weights(&[0.0; 4]).iter().all(|w| w.1 == 1.0));
    model.local_model(&[0.0, 0.0, 0.0, 0.0], &mut lm);
    assert!(lm.b_pinv.iter().chain(&lm.h).all(|v| v.is_finite()));
}

#[test]
fn weighted_model_is_sync() {
    fn assert_sync<S: Sync + Send>() {}
    assert_sync::<WeightedModel>();
    // Concurrent queries agree with sequential ones.
    let samples = random_samples(2, 400, 51);
    let model = WeightedModel::fit(2, &samples, &test_config(20)).unwrap();
    let ys: Vec<[f64; 4]> = samples.iter().take(64).map(|s| [s.y[0] + 0.01, s.y[1], s.y[2], s.y[3]]).collect();
    use rayon::prelude::*;
    let par: Vec<[f64; 4]> = ys
        .par_iter()
        .map(|y| {
            let mut lm = LocalModel::<f64>::new(2);
            model.local_model(y, &mut lm);
            [lm.h[0], lm.h[1], lm.b[2], lm.b_pinv[1]]
        })
        .collect();
    for (y, p) in ys.iter().zip(&par) {
        let mut lm = LocalModel::<f64>::new(2);
        model.local_model(y, &mut lm);
        assert_eq!([lm.h[0], lm.h[1], lm.b[2], lm.b_pinv[1]], *p);
    }
}

/// Information only: `cargo test --release -- --ignored --nocapture timing`.
#[test]
#[ignore]
fn timing_of_one_weighted_query() {
    let samples = random_samples(2, 60_000, 61);
    let t0 = std::time::Instant::now();
    let model = WeightedModel::fit(2, &samples, &test_config(100)).unwrap();
    println!("fit of 60 000 samples: {:?}", t0.elapsed());
    let mut rng = TestRng::new(62);
    let ys: Vec<[f64; 4]> = (0..5000).map(|_| [0; 4].map(|_| rng.range(-1.0, 1.0))).collect();
    let mut lm = LocalModel::<f64>::new(2);
    let mut acc = 0.0;
    let t0 = std::time::Instant::now();
    for y in &ys {
        model.local_model(y, &mut lm);
        acc += lm.h[1];
    }
    let per = t0.elapsed() / ys.len() as u32;
    let t1 = std::time::Instant::now();
    for y in &ys {
        acc += model.neighbour_weights(y).len() as f64;
    }
    let search = t1.elapsed() / ys.len() as u32;
    println!("one weighted query (K=100, N=60000, D=2): {per:?} (neighbour search alone {search:?}) [{acc}]");
}

/// Information only, on the default run's model and the states its rollouts visit:
/// `cargo test --release --lib -- --ignored --nocapture timing_on_the_default`.
#[test]
#[ignore]
fn timing_on_the_default_run() {
    use crate::engine::{BatchRequest, CpuEngine, Engine};
    let cfg = crate::config::Config::embedded().validate().unwrap();
    let prep = crate::eval::Prepared::new(&cfg, crate::eval::RunData::default()).unwrap();
    let learned = prep.model(&cfg).unwrap();
    let crate::model::Model::Weighted(model) = &learned else { panic!("the default model is weighted") };
    let setup = prep.setup(&cfg, &prep.control, false);
    let mut moments = crate::metrics::Moments::new(prep.terms.steps, prep.system.dof());
    let req = BatchRequest { first: 0, count: 32, record_below: 32, collect_samples: false };
    let out = CpuEngine::<f64>::new(&prep.terms).run_batch(&setup, &learned, &req, &mut moments, &|_| {}).unwrap();
    let states: Vec<[f64; 4]> = out
        .trajectories
        .iter()
        .flat_map(|t| t.states.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]))
        .filter(|y| y.iter().all(|v| v.is_finite()))
        .collect();
    // CPU time of this thread (ns), not wall time: the machine may be shared.
    let cpu = || -> f64 {
        let s = std::fs::read_to_string("/proc/thread-self/schedstat").unwrap_or_default();
        s.split_whitespace().next().and_then(|v| v.parse().ok()).unwrap_or(f64::NAN)
    };
    let mut lm = LocalModel::<f64>::new(2);
    let mut acc = 0.0;
    let Index::D2(t) = &model.index else { unreachable!() };
    let t_trees = t;
    for round in 0..3 {
        let t0 = cpu();
        for y in &states {
            model.local_model(y, &mut lm);
            acc += lm.h[1];
        }
        let per = (cpu() - t0) * 1e-3 / states.len() as f64;
        let (t1, mut best) = (cpu(), Scratch::default());
        for y in &states {
            acc += model.neighbourhood(t, y, &mut best).1;
        }
        let search = (cpu() - t1) * 1e-3 / states.len() as f64;
        if round == 0 {
            // kiddo's immutable tree on the same states, the K + 2 nearest, sorted (it
            // allocates its answer; no tie rule).
            use kiddo::{ImmutableKdTree, SquaredEuclidean};
            let points: Vec<[f64; 4]> = (0..model.sample_count()).map(|i| to_array::<4>(&model.xs[i * 7..])).collect();
            let kd = ImmutableKdTree::<f64, 4>::new_from_slice(&points).expect("kiddo builds");
            let m = std::num::NonZeroUsize::new(model.cfg.neighbours + 2).unwrap();
            let t = cpu();
            for y in &states {
                acc += kd.query(y).nearest_n::<SquaredEuclidean<f64>>(m).execute()[3].distance;
            }
            println!("kiddo ImmutableKdTree nearest_n: {:.2} µs", (cpu() - t) * 1e-3 / states.len() as f64);
            let (t, mut cold) = (cpu(), Scratch::default());
            for y in &states {
                cold.recent = Default::default();
                acc += model.neighbourhood(t_trees, y, &mut cold).1;
            }
            println!("own tree without the per-thread bound: {:.2} µs", (cpu() - t) * 1e-3 / states.len() as f64);
        }
        let t2 = cpu();
        for y in &states {
            acc += model.theta::<2, 4, 7>(t, y, &mut best).map_or(0.0, |(th, _)| th[(1, 4)]);
        }
        let theta = (cpu() - t2) * 1e-3 / states.len() as f64;
        println!(
            "round {round}: {} samples, {} queries: {per:.2} µs CPU per query; search {search:.2}, search + θ {theta:.2} [{acc}]",
            model.sample_count(),
            states.len()
        );
    }
}
