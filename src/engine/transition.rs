//! What both engines record about each step of a rollout, written once: the divergence
//! test (docs/math.md §9), the corrective-action shares, and per observed transition
//! `y_k --u_k--> y_{k+1}` the prediction errors and the regression sample handed to online
//! learners. (The GPU engine runs the divergence test and the shares in-shader, mirroring
//! [`diverged`] and [`add_control_shares`] in `shaders/step.wgsl`.)

use super::RolloutSetup;
use crate::control::ControlSignals;
use crate::metrics::StatSums;
use crate::model::{LocalModel, Samples};
use crate::scalar::Real;
use crate::system::{MAX_LINKS, MAX_STATE};

/// Divergence bound per joint, `5·max_k σ_ki` (docs/math.md §9), from the learned position
/// standard deviations (T rows of D).
pub fn divergence_bounds(learned_std: &[Vec<f64>]) -> Vec<f64> {
    let dof = learned_std.first().map_or(0, Vec::len);
    (0..dof).map(|i| 5.0 * learned_std.iter().map(|s| s[i]).fold(0.0, f64::max)).collect()
}

/// The divergence test on `y_k` (docs/math.md §9): writes `q_ki − μ_ki` to `deviations` (D) and
/// returns whether a position left its bound or a velocity is not finite.
#[inline]
pub fn diverged<T: Real>(y: &[T], mu_k: &[T], bounds: &[f64], deviations: &mut [f64]) -> bool {
    let mut out = false;
    for (i, dev) in deviations.iter_mut().enumerate() {
        *dev = y[2 * i].to_f64() - mu_k[2 * i].to_f64();
        // Written as "not inside" so that a NaN deviation counts as diverged.
        let inside = dev.abs() <= bounds[i];
        if !inside || !y[2 * i + 1].is_finite() {
            out = true;
        }
    }
    out
}

fn norm<T: Real>(v: &[T]) -> f64 {
    v.iter().map(|x| x.to_f64() * x.to_f64()).sum::<f64>().sqrt()
}

/// Ratio with a 0/0 guard: steps where the denominator vanishes count as 0.
fn ratio(num: f64, den: f64) -> f64 {
    if den > 0.0 { num / den } else { 0.0 }
}

/// Adds one controlled step's `‖u_PD‖ / (‖u_PD‖ + ‖u_MB‖)` and `‖uᶜ_MB − u_MB‖ / ‖u_MB‖`
/// (docs/math.md §9) to `stats`.
#[inline]
pub fn add_control_shares<T: Real>(s: &ControlSignals<T>, d: usize, stats: &mut StatSums) {
    let (n_pd, n_mb) = (norm(&s.u_pd[..d]), norm(&s.u_mb[..d]));
    let n_clip = (0..d).map(|j| (s.u_clipped[j] - s.u_mb[j]).to_f64().powi(2)).sum::<f64>().sqrt();
    stats.pd_share += ratio(n_pd, n_pd + n_mb);
    stats.clipped += ratio(n_clip, n_mb);
    stats.control_steps += 1;
}

/// One observed step of a rollout (n = 2D states, D controls), in the engine's scalar.
pub struct Transition<'a, T> {
    /// `y_k`.
    pub y: &'a [T],
    /// Where the model was queried at step k (see [`crate::control::Aim`]).
    pub query: &'a [T],
    /// The applied `u_k`.
    pub u: &'a [T],
    /// `y_{k+1}`.
    pub y_next: &'a [T],
}

/// Whether [`observe`] has anything to do for this run.
pub fn wants_observation(setup: &RolloutSetup, collect_samples: bool) -> bool {
    setup.measure_prediction || collect_samples
}

/// Records transition `tr`, where the model answered `local`: with
/// `setup.measure_prediction` its three prediction errors go to `stats`; with `samples`,
/// a finite transition becomes the sample `[y_k; u_k] → (y_{k+1} − y_k)/dt`.
pub fn observe<T: Real>(
    setup: &RolloutSetup,
    local: &LocalModel<T>,
    tr: &Transition<T>,
    stats: &mut StatSums,
    samples: Option<&mut Samples>,
) {
    let (n, d) = (local.n, local.d);
    let dt = setup.terms.dt;
    let (mut y, mut u, mut ydot, mut query) = ([0.0; MAX_STATE], [0.0; MAX_LINKS], [0.0; MAX_STATE], [0.0; MAX_STATE]);
    let f64_of = |dst: &mut [f64], src: &[T]| dst.iter_mut().zip(src).for_each(|(a, b)| *a = b.to_f64());
    f64_of(&mut y[..n], tr.y);
    f64_of(&mut query[..n], tr.query);
    f64_of(&mut u[..d], tr.u);
    for ((yd, next), yk) in ydot[..n].iter_mut().zip(tr.y_next).zip(&y) {
        *yd = (next.to_f64() - yk) / dt;
    }
    if setup.measure_prediction {
        prediction_errors(setup, local, &query[..n], &u[..d], &ydot[..n], stats);
    }
    if let Some(out) = samples
        && ydot[..n].iter().chain(&u[..d]).all(|v| v.is_finite())
    {
        out.push(&y[..n], &u[..d], &ydot[..n]);
    }
}

/// Adds the three prediction errors (docs/math.md §9) of step `(y, u) → ẏ_obs` to `stats`;
/// `y` is where the model was queried, compared with the system's central-difference
/// linearisation.
fn prediction_errors<T: Real>(
    s: &RolloutSetup,
    local: &LocalModel<T>,
    y: &[f64],
    u: &[f64],
    ydot_obs: &[f64],
    stats: &mut StatSums,
) {
    let d = local.d;
    let truth = s.system.input_linearisation(y, u);
    let (mut db, mut bstar, mut dh, mut hstar, mut dy, mut ny) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (i, &obs) in ydot_obs.iter().enumerate() {
        let h = local.h[i].to_f64();
        let mut pred = h;
        for (j, &uj) in u.iter().enumerate() {
            let (b, b_true) = (local.b_at(i, j).to_f64(), truth.b[i * d + j]);
            pred += b * uj;
            db += (b - b_true).abs();
            bstar += b_true.abs();
        }
        dh += (h - truth.h[i]).powi(2);
        hstar += truth.h[i].powi(2);
        dy += (pred - obs).powi(2);
        ny += obs.powi(2);
    }
    stats.pred_ydot += ratio(dy.sqrt(), ny.sqrt());
    stats.pred_b += ratio(db, bstar);
    stats.pred_h += ratio(dh.sqrt(), hstar.sqrt());
    stats.pred_steps += 1;
}
