//! Via-point conditioning (`promp.via`, `batch-eval --via`): the executed ProMP is the
//! Gaussian conditional of the learned one, and the rollouts follow it through the via-point.

mod common;

use nalgebra::{DMatrix, DVector};
use promp_rollout::config::{ModelKind, SystemKind, ViaPoint};
use promp_rollout::control::LawKind;
use promp_rollout::eval::{Engines, Prepared, RunData, Silent};
use promp_rollout::tasks::run;

/// The exact model under the discrete law, 400 rollouts recorded, conditioned at t = 1.5 s on
/// q = (0.3, −0.2) with std 0.05: the rollouts' positions at t = 1.5 s have the conditioned
/// marginal's mean and standard deviation, computed here from the unconditioned ProMP by the
/// Gaussian conditional of the positions at that time, `C − C (C + std² I)⁻¹ C`.
#[test]
fn rollouts_follow_the_conditioned_marginal_at_the_via_point() {
    let mut c = common::plain(SystemKind::DoublePendulum, ModelKind::Analytic, 400);
    c.control.law = LawKind::Discrete;
    c.output.csv_rollouts = 400;
    let plain = Prepared::new(&c.validate().unwrap(), RunData::default()).unwrap();
    let (t, q, std) = (1.5, [0.3, -0.2], 0.05);
    c.promp.via = vec![ViaPoint { t, q: q.to_vec(), std }];
    let ev = run(&c, Engines::Configured, &Silent).unwrap();
    let k = ev.times.iter().position(|&x| (x - t).abs() < 1e-9).unwrap();

    // The conditioned marginal of the positions at t from the unconditioned ProMP.
    let p = &plain.promp;
    let (mean, cov) = (p.state_mean(t), p.state_cov(t));
    let rows = [0, 2];
    let m0 = DVector::from_iterator(2, rows.iter().map(|&r| mean[r]));
    let noise = p.obs_noise * p.obs_noise;
    let cw = DMatrix::from_fn(2, 2, |i, j| cov[(rows[i], rows[j])]) - DMatrix::identity(2, 2) * noise;
    let gain = &cw * (&cw + DMatrix::identity(2, 2) * (std * std)).try_inverse().unwrap();
    let want_mean = &m0 + &gain * (DVector::from_column_slice(&q) - &m0);
    let want_cov = &cw - &gain * &cw + DMatrix::identity(2, 2) * noise;
    for i in 0..2 {
        let want_sd = want_cov[(i, i)].sqrt();
        assert!((ev.learned_mean[k][i] - want_mean[i]).abs() < 1e-9, "joint {i}: executed ProMP's mean");
        assert!((ev.learned_std[k][i] - want_sd).abs() < 1e-9, "joint {i}: executed ProMP's sd");
        let x: Vec<f64> = ev.main.trajectories.iter().map(|tr| tr.states[k * 4 + 2 * i]).collect();
        let n = x.len() as f64;
        let m = x.iter().sum::<f64>() / n;
        let s = (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        eprintln!("joint {i}: rollouts {m:.4} ± {s:.4}, conditioned {:.4} ± {want_sd:.4}", want_mean[i]);
        // The mean within 4 standard errors, the sd within 15 %.
        assert!((m - want_mean[i]).abs() < 4.0 * want_sd / n.sqrt(), "joint {i}: mean {m} vs {}", want_mean[i]);
        assert!((s / want_sd - 1.0).abs() < 0.15, "joint {i}: sd {s} vs {want_sd}");
    }
    assert_eq!(ev.main.metrics.diverged, 0);
}
