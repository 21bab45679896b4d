//! Mean ± sd over runs: of each metric (seed noise, docs/math.md §9), and of the online
//! learning curves batch by batch (the thesis' figures 4.6, 4.8 and 5.1 average ten runs).

use crate::eval::Evaluation;
use crate::metrics::registry::{CURVE, METRICS, Metric};
use serde::Serialize;
use serde::ser::{SerializeMap, Serializer};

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
    /// No run has the value.
    pub const NONE: Stat = Stat { mean: f64::NAN, sd: f64::NAN, n: 0 };

    pub fn of(values: impl IntoIterator<Item = Option<f64>>) -> Self {
        let v: Vec<f64> = values.into_iter().flatten().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Self::NONE;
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

/// Mean ± sd of each metric of a list of the registry; serialised as `name: Stat` in the
/// list's order.
#[derive(Clone, Debug)]
pub struct MetricStats(Vec<(&'static Metric, Stat)>);

impl MetricStats {
    fn of(metrics: &[&'static Metric], stat: impl Fn(&Metric) -> Stat) -> Self {
        Self(metrics.iter().map(|&m| (m, stat(m))).collect())
    }

    /// The statistic of `m`; [`Stat::NONE`] where `m` is not in the list (a learning curve's
    /// batch has no `dist_error`).
    pub fn get(&self, m: &Metric) -> Stat {
        self.0.iter().find(|(x, _)| x.name == m.name).map_or(Stat::NONE, |&(_, s)| s)
    }
}

impl Serialize for MetricStats {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (m, stat) in &self.0 {
            map.serialize_entry(m.name, stat)?;
        }
        map.end()
    }
}

/// Mean ± sd over the runs of one variant and arm.
#[derive(Clone, Debug, Serialize)]
pub struct ArmStats {
    /// Each metric of [`METRICS`] of the configured model's runs (one that needs PD or
    /// clipping over the runs with it on).
    #[serde(flatten)]
    pub metrics: MetricStats,
    /// The thesis' baseline's dist_error (analytic model, the run's law, no corrections).
    pub baseline: Stat,
    /// The exact-model reference's dist_error (analytic model, discrete law, no corrections).
    pub reference: Stat,
    pub wall_seconds: Stat,
}

impl ArmStats {
    pub fn of(runs: &[&Evaluation]) -> Self {
        let over = |f: &dyn Fn(&Evaluation) -> Option<f64>| Stat::of(runs.iter().map(|e| f(e)));
        let metrics = MetricStats::of(&METRICS, |m| {
            over(&|e| m.value(&e.main.metrics, e.config.control.pd, e.config.control.clip))
        });
        Self {
            metrics,
            baseline: over(&|e| e.baseline_metrics().dist_error),
            reference: over(&|e| e.reference_metrics().dist_error),
            wall_seconds: over(&|e| Some(e.wall_seconds)),
        }
    }

    /// The statistic of metric `m`.
    pub fn get(&self, m: &Metric) -> Stat {
        self.metrics.get(m)
    }
}

/// One batch of an online curve over the runs.
#[derive(Clone, Debug, Serialize)]
pub struct CurveStat {
    pub rollouts_done: usize,
    /// Each metric of [`CURVE`] of the batch.
    #[serde(flatten)]
    pub metrics: MetricStats,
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
            .map(|b| CurveStat {
                rollouts_done: runs[0].main.curve[b].rollouts_done,
                metrics: MetricStats::of(&CURVE, |m| Stat::of(runs.iter().map(|e| (m.get)(&e.main.curve[b].metrics)))),
            })
            .collect();
        Self { points }
    }

    /// The mean of metric `m` over the first and over the last tenth of the batches (at
    /// least one batch each); `None` without a curve or without values.
    pub fn falls(&self, m: &Metric) -> Option<(f64, f64)> {
        let n = self.points.len();
        if n < 2 {
            return None;
        }
        let w = (n / 10).max(1);
        let mean = |pts: &[CurveStat]| {
            let s = Stat::of(pts.iter().map(|p| Some(p.metrics.get(m).mean)));
            (s.n > 0).then_some(s.mean)
        };
        Some((mean(&self.points[..w])?, mean(&self.points[n - w..])?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::registry::PRED_ERR_YDOT;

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
        CurveStat { rollouts_done: 0, metrics: MetricStats::of(&CURVE, |_| s) }
    }

    #[test]
    fn falls_compares_the_first_and_last_tenth() {
        let c = CurveStats { points: (0..20).map(|i| point(20.0 - i as f64)).collect() };
        // Tenths of 20 batches are 2 batches: (20 + 19)/2 and (2 + 1)/2.
        assert_eq!(c.falls(&PRED_ERR_YDOT), Some((19.5, 1.5)));
        assert_eq!(CurveStats { points: vec![point(1.0)] }.falls(&PRED_ERR_YDOT), None);
        // A batch has no dist_error.
        assert_eq!(c.points[0].metrics.get(&crate::metrics::registry::DIST_ERROR).n, 0);
    }
}
