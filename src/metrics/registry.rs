//! The one table of a run's scalar metrics: each one's name, labels, value and when it
//! means something. The stdout table, `learning_curve.csv` and its figure, and `reproduce`'s
//! statistics iterate it; `summary.json` serialises [`RunMetrics`] itself, under the same
//! names.
//!
//! A new scalar metric is a field of [`RunMetrics`], the code that computes it, and its row
//! here (in [`METRICS`], and in [`CURVE`] where a batch alone has it).

use super::{NullReport, Quantiles, RunMetrics};

/// The corrective action a metric measures: it has a value only where that action is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Needs {
    Nothing,
    /// The PD backup (`control.pd`).
    Pd,
    /// The rate limit (`control.clip`).
    Clip,
}

impl Needs {
    /// Whether the metric means something in a run with these actions on.
    pub fn on(self, pd: bool, clip: bool) -> bool {
        match self {
            Needs::Nothing => true,
            Needs::Pd => pd,
            Needs::Clip => clip,
        }
    }
}

/// One scalar metric of a run (docs/math.md §9, docs/verdict.md).
#[derive(Debug)]
pub struct Metric {
    /// Its key in `summary.json`, `report.json` and `learning_curve.csv`.
    pub name: &'static str,
    /// Its row in the stdout table (indented under the metric it tests).
    pub label: &'static str,
    /// Words and unit, for figure titles.
    pub title: &'static str,
    /// Its value; `None` where the run has none (see the field of [`RunMetrics`]).
    pub get: fn(&RunMetrics) -> Option<f64>,
    pub needs: Needs,
    /// For a calibrated p-value: the null quantiles of its statistic, which the stdout table
    /// prints under it (`None` where the table shows none).
    pub null: Option<fn(&NullReport) -> Option<Quantiles>>,
}

impl Metric {
    /// Its value in a run with these actions on (`None` where it needs one that is off).
    pub fn value(&self, m: &RunMetrics, pd: bool, clip: bool) -> Option<f64> {
        if self.needs.on(pd, clip) { (self.get)(m) } else { None }
    }
}

/// A row measuring nothing corrective, without a null.
const fn plain(
    name: &'static str,
    label: &'static str,
    title: &'static str,
    get: fn(&RunMetrics) -> Option<f64>,
) -> Metric {
    Metric { name, label, title, get, needs: Needs::Nothing, null: None }
}

pub static DIST_ERROR: Metric = plain("dist_error", "dist_error", "distribution error (per σ̄)", |m| m.dist_error);
pub static P_VALUE: Metric = Metric {
    null: Some(|n| Some(n.dist_error)),
    ..plain("p_value", "  p_value", "p-value of dist_error", |m| m.p_value)
};
pub static DIST_ERROR_MAX: Metric =
    plain("dist_error_max", "dist_error_max", "largest distribution error (per σ̄)", |m| m.dist_error_max);
pub static CORR_ERROR: Metric = plain("corr_error", "corr_error", "correlation error across time", |m| m.corr_error);
/// Not the verdict's test: the table prints no null under it.
pub static CORR_P_VALUE: Metric = plain("corr_p_value", "  corr p_value", "p-value of corr_error", |m| m.corr_p_value);
pub static DIVERGED_FRACTION: Metric =
    plain("diverged_fraction", "diverged_fraction", "diverged fraction", |m| Some(m.diverged_fraction));
pub static PD_SHARE: Metric = Metric { needs: Needs::Pd, ..plain("pd_share", "pd_share", "PD share", |m| m.pd_share) };
pub static CLIPPED: Metric = Metric { needs: Needs::Clip, ..plain("clipped", "clipped", "clipped", |m| m.clipped) };
pub static PRED_ERR_YDOT: Metric =
    plain("pred_err_ydot", "pred_err_ydot", "prediction error of ẏ", |m| m.pred_err_ydot);
pub static PRED_ERR_B: Metric = plain("pred_err_B", "pred_err_B", "prediction error of B", |m| m.pred_err_b);
pub static PRED_ERR_H: Metric = plain("pred_err_h", "pred_err_h", "prediction error of h", |m| m.pred_err_h);
pub static PUSH_DEFLECTION: Metric =
    plain("push_deflection", "push_deflection", "push deflection, rad", |m| m.push_deflection);

/// Every metric, in the stdout table's order.
pub static METRICS: [&Metric; 12] = [
    &DIST_ERROR,
    &P_VALUE,
    &DIST_ERROR_MAX,
    &CORR_ERROR,
    &CORR_P_VALUE,
    &DIVERGED_FRACTION,
    &PD_SHARE,
    &CLIPPED,
    &PRED_ERR_YDOT,
    &PRED_ERR_B,
    &PRED_ERR_H,
    &PUSH_DEFLECTION,
];

/// The metrics one batch of rollouts has ([`RunMetrics::of_steps`]), in
/// `learning_curve.csv`'s column order.
pub static CURVE: [&Metric; 6] = [&DIVERGED_FRACTION, &PRED_ERR_YDOT, &PRED_ERR_B, &PRED_ERR_H, &PD_SHARE, &CLIPPED];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_the_curve_is_a_subset() {
        for (i, m) in METRICS.iter().enumerate() {
            assert!(METRICS[..i].iter().all(|o| o.name != m.name), "{} twice", m.name);
        }
        assert!(CURVE.iter().all(|c| METRICS.iter().any(|m| m.name == c.name)));
    }

    /// The names are `summary.json`'s keys.
    #[test]
    fn names_are_the_json_keys() {
        let m = RunMetrics::of_steps(&Default::default(), 0, 0);
        let json = serde_json::to_value(&m).unwrap();
        for metric in METRICS {
            assert!(json.get(metric.name).is_some(), "{} is no key of summary.json", metric.name);
        }
    }
}
