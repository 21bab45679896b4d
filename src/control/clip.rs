//! Rate clipping of the model-based signal (thesis §3.1.4, docs/math.md §8).
//!
//! Limits come from a second ProMP fitted, on the same basis, to the demonstrations' motor
//! signals: per joint, the `quantile` over k of `|φ̇_kᵀ μ_w^u|`. The deterministic
//! model-based signal is then rate limited:
//! `uᶜ_k = uᶜ_{k−1} + clamp(u_MB,k − uᶜ_{k−1}, ±limit·dt)`, `uᶜ_0 = u_MB,0`.

use crate::promp::Promp;
use crate::scalar::Real;
use serde::{Deserialize, Serialize};

/// What the rate limit applies to (`control.clip_mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClipMode {
    /// The model-based signal itself (thesis §3.1.4).
    Signal,
    /// With the shadow PD reference: the difference `u_MB(y) − u_MB(r)` between the rollout's
    /// and the shadow's model-based signals, added back to the shadow's signal. An exact model
    /// has `y ≡ r`, so it is never clipped. Without the shadow (PD off, or the thesis'
    /// reference) the signal itself is clipped.
    Shadow,
    /// With a plan ([`super::plan`]): the difference `u_MB(y) − u_MB(p)` to the model-based
    /// signal at the rollout's plan `p_k` (one more model query per step), added back to the
    /// plan's signal. Without a plan the signal itself is clipped.
    Plan,
}

crate::names::names!(ClipMode { Signal => "signal", Shadow => "shadow", Plan => "plan" });

/// Rate limits (units of u per second) per joint, from the motor-signal ProMP.
///
/// Quantile by the nearest-rank rule: the `⌈q·T⌉`-th smallest of the T values.
pub fn rate_limits(motor: &Promp, times: &[f64], quantile: f64) -> Vec<f64> {
    let m = motor.basis.len();
    let values: Vec<_> = times.iter().map(|&t| motor.basis.eval(t).dphi).collect();
    (0..motor.dof)
        .map(|i| {
            let w = motor.mu_w.rows(i * m, m);
            let mut rates: Vec<f64> =
                values.iter().map(|dphi| dphi.iter().zip(w.iter()).map(|(a, b)| a * b).sum::<f64>().abs()).collect();
            rates.sort_by(f64::total_cmp);
            let rank = ((quantile * rates.len() as f64).ceil() as usize).clamp(1, rates.len());
            rates[rank - 1]
        })
        .collect()
}

/// `out = prev + clamp(u_mb − prev, ±max_step)` per joint (`max_step = limit·dt`).
#[inline]
pub fn rate_clip<T: Real>(prev: &[T], u_mb: &[T], max_step: &[T], out: &mut [T]) {
    for i in 0..out.len() {
        let delta = u_mb[i] - prev[i];
        let lim = max_step[i];
        // Within the limit the signal passes unchanged (bit for bit: switching clipping on with
        // a loose limit changes nothing); NaN propagates (a diverging rollout stays visible).
        out[i] = if delta > lim {
            prev[i] + lim
        } else if delta < -lim {
            prev[i] - lim
        } else {
            u_mb[i]
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipped_signal_never_changes_faster_than_its_limit() {
        let max_step = [0.5, 2.0];
        let mut prev = [0.0, 0.0];
        let mut rng = crate::rng::TestRng::new(3);
        for _ in 0..1000 {
            let r = rng.range(-10.0, 10.0);
            let u_mb = [r, -r * 0.3];
            let mut out = [0.0; 2];
            rate_clip(&prev, &u_mb, &max_step, &mut out);
            for i in 0..2 {
                assert!((out[i] - prev[i]).abs() <= max_step[i] + 1e-15);
                // Within the limit the signal is passed through unchanged.
                if (u_mb[i] - prev[i]).abs() <= max_step[i] {
                    assert_eq!(out[i], u_mb[i]);
                }
            }
            prev = out;
        }
    }
}
