//! Mean ± sd over runs: of each metric (seed noise, docs/math.md §9), and of the online
//! learning curves batch by batch (the thesis' figures 4.6, 4.8 and 5.1 average ten runs).

use crate::eval::{CurvePoint, Evaluation};
use crate::metrics::RunMetrics;
use serde::Serialize;

/// Mean and sample standard deviation of the runs where the value exists.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Stat {
    /// NaN (`null` in JSON) when no run has the value.
    pub mean: f64,
    /// 0 for a single run; NaN when none.
    pub sd: f64,
    /// Runs with the value.
    pub n: usize,
}

impl Stat {
    pub fn of(values: impl IntoIterator<Item = Option<f64>>) -> Self {
        let v: Vec<f64> = values.into_iter().flatten().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Self { mean: f64::NAN, sd: f64::NAN, n };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 { (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt() } else { 0.0 };
        Self { mean, sd, n }
    }

    /// `0.123 ± 0.045`, `0.123` for one run, `–` for none.
    pub fn short(&self) -> String {
        match self.n {
            0 => "–".into(),
            1 => format!("{:.3}", self.mean),
            _ => format!("{:.3} ± {:.3}", self.mean, self.sd),
        }
    }
}

/// Mean ± sd over the runs of one variant and arm.
#[derive(Clone, Debug, Serialize)]
pub struct ArmStats {
    pub dist_error: Stat,
    pub dist_error_max: Stat,
    /// The calibrated test's p-value of dist_error (docs/verdict.md).
    pub p_value: Stat,
    /// corr_error: the correlation across time the rollouts miss.
    pub corr_error: Stat,
    pub diverged: Stat,
    /// The thesis' baseline's dist_error (analytic model, the run's law, no corrections).
    pub baseline: Stat,
    /// The exact-model reference's dist_error (analytic model, discrete law, no corrections).
    pub reference: Stat,
    pub pd_share: Stat,
    pub clipped: Stat,
    pub pred_err_ydot: Stat,
    #[serde(rename = "pred_err_B")]
    pub pred_err_b: Stat,
    pub pred_err_h: Stat,
    pub wall_seconds: Stat,
}

impl ArmStats {
    pub fn of(runs: &[&Evaluation]) -> Self {
        let over = |f: &dyn Fn(&Evaluation) -> Option<f64>| Stat::of(runs.iter().map(|e| f(e)));
        let main = |f: fn(&RunMetrics) -> Option<f64>| over(&|e| f(&e.main.metrics));
        Self {
            dist_error: main(|m| m.dist_error),
            dist_error_max: main(|m| m.dist_error_max),
            p_value: main(|m| m.p_value),
            corr_error: main(|m| m.corr_error),
            diverged: main(|m| Some(m.diverged_fraction)),
            baseline: over(&|e| e.baseline_metrics().dist_error),
            reference: over(&|e| e.reference_metrics().dist_error),
            pd_share: over(&|e| e.config.control.pd.then_some(e.main.metrics.pd_share).flatten()),
            clipped: over(&|e| e.config.control.clip.then_some(e.main.metrics.clipped).flatten()),
            pred_err_ydot: main(|m| m.pred_err_ydot),
            pred_err_b: main(|m| m.pred_err_b),
            pred_err_h: main(|m| m.pred_err_h),
            wall_seconds: over(&|e| Some(e.wall_seconds)),
        }
    }
}

/// One batch of an online curve over the runs.
#[derive(Clone, Debug, Serialize)]
pub struct CurveStat {
    pub rollouts_done: usize,
    pub ydot: Stat,
    pub b: Stat,
    pub h: Stat,
    pub pd_share: Stat,
    pub clipped: Stat,
    pub diverged: Stat,
}

/// The learning curves of the runs, batch by batch (empty offline).
#[derive(Clone, Debug, Default, Serialize)]
pub struct CurveStats {
    pub points: Vec<CurveStat>,
}

impl CurveStats {
    pub fn of(runs: &[&Evaluation]) -> Self {
        let len = runs.iter().map(|e| e.main.curve.len()).min().unwrap_or(0);
        let points = (0..len)
            .map(|b| {
                let at = |f: fn(&CurvePoint) -> Option<f64>| Stat::of(runs.iter().map(|e| f(&e.main.curve[b])));
                CurveStat {
                    rollouts_done: runs[0].main.curve[b].rollouts_done,
                    ydot: at(|p| p.pred_err_ydot),
                    b: at(|p| p.pred_err_b),
                    h: at(|p| p.pred_err_h),
                    pd_share: at(|p| p.pd_share),
                    clipped: at(|p| p.clipped),
                    diverged: at(|p| Some(p.diverged_fraction)),
                }
            })
            .collect();
        Self { points }
    }

    /// The mean of `get` over the first and over the last tenth of the batches (at least
    /// one batch each); `None` without a curve or without values.
    pub fn falls(&self, get: impl Fn(&CurveStat) -> Stat) -> Option<(f64, f64)> {
        let n = self.points.len();
        if n < 2 {
            return None;
        }
        let w = (n / 10).max(1);
        let mean = |pts: &[CurveStat]| {
            let s = Stat::of(pts.iter().map(|p| Some(get(p).mean)));
            (s.n > 0).then_some(s.mean)
        };
        Some((mean(&self.points[..w])?, mean(&self.points[n - w..])?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_is_the_sample_mean_and_sd_of_the_values_that_exist() {
        let s = Stat::of([Some(1.0), None, Some(3.0), Some(f64::NAN)]);
        assert_eq!((s.mean, s.n), (2.0, 2));
        assert!((s.sd - 2f64.sqrt()).abs() < 1e-15);
        assert_eq!(s.short(), "2.000 ± 1.414");
        assert_eq!(Stat::of([Some(0.5)]).short(), "0.500");
        let none = Stat::of([None]);
        assert!(none.mean.is_nan() && none.n == 0);
        assert_eq!(none.short(), "–");
    }

    fn point(ydot: f64) -> CurveStat {
        let s = Stat::of([Some(ydot)]);
        CurveStat { rollouts_done: 0, ydot: s, b: s, h: s, pd_share: s, clipped: s, diverged: s }
    }

    #[test]
    fn falls_compares_the_first_and_last_tenth() {
        let c = CurveStats { points: (0..20).map(|i| point(20.0 - i as f64)).collect() };
        // Tenths of 20 batches are 2 batches: (20 + 19)/2 and (2 + 1)/2.
        assert_eq!(c.falls(|p| p.ydot), Some((19.5, 1.5)));
        assert_eq!(CurveStats { points: vec![point(1.0)] }.falls(|p| p.ydot), None);
    }
}
