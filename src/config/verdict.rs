//! The settings of the verdict and its controls (docs/verdict.md): the thresholds of
//! `reproduces`, the compliance push, and their checks.

use super::{Config, ConfigError, ModelKind, invalid};
use crate::model::gp::GpLabel;
use serde::{Deserialize, Serialize};

/// An external torque applied for one control step (`control.push`, `--push T:TAU1,..`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Push {
    /// Start of the step it is applied over, s (rounded to the control grid).
    pub t: f64,
    /// Torque per joint, N·m.
    pub torque: Vec<f64>,
}

impl std::str::FromStr for Push {
    type Err = String;

    /// `T:TAU1,TAU2,..`, e.g. `1.0:5,0`.
    fn from_str(text: &str) -> Result<Self, String> {
        let (t, torque) = text.split_once(':').ok_or_else(|| format!("{text:?} is not T:TAU1,TAU2,.."))?;
        let number = |s: &str, what: &str| {
            s.trim().parse::<f64>().map_err(|_| format!("{text:?}: {what} {s:?} is not a number"))
        };
        let t = number(t, "time")?;
        let torque = torque.split(',').map(|s| number(s, "torque")).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { t, torque })
    }
}

impl super::ControlConfig {
    /// The first setting here that only the CPU engines run ([`crate::control::cpu_only_setting`]).
    pub fn cpu_only(&self) -> Option<&'static str> {
        let clip_mode = if self.clip { self.clip_mode } else { crate::control::ClipMode::Signal };
        let gain_mode = if self.pd { self.pd_gain_mode } else { crate::control::PdGainMode::Fixed };
        crate::control::cpu_only_setting(self.push.is_some(), self.feedforward, clip_mode, gain_mode)
    }
}

/// The verdict's thresholds (`[verdict]`, docs/verdict.md): what `reproduces` requires.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VerdictConfig {
    /// Replicates of the null distribution of `dist_error` (sets of iid ProMP samples).
    pub null_replicates: usize,
    /// Smallest `p_value` of the calibrated distribution test.
    pub p_min: f64,
    /// Largest `diverged_fraction`.
    pub max_diverged: f64,
    /// Largest `pd_share` (correction effort of the PD backup).
    pub max_pd_share: f64,
    /// Largest `clipped` (correction effort of the rate limit).
    pub max_clipped: f64,
    /// Largest `pred_err_B` of a learned forward model along the executed states
    /// (`model_accurate`: the simulation knows the true `B`).
    #[serde(rename = "max_pred_err_B")]
    pub max_pred_err_b: f64,
    /// Largest `pred_err_h` of a learned forward model along the executed states.
    pub max_pred_err_h: f64,
}

/// Null replicates allowed: fewer make the p-value coarser than the 0.01 it is compared with.
const NULL_REPLICATES: std::ops::RangeInclusive<usize> = 100..=100_000;

impl Config {
    /// The checks of the keys above, the demonstrations' torque noise and the model's
    /// `b_scale` (part of [`Config::validate`]).
    pub(super) fn check_verdict_settings(&self, dof: usize) -> Result<(), ConfigError> {
        let v = &self.verdict;
        if !NULL_REPLICATES.contains(&v.null_replicates) {
            return Err(invalid(
                "verdict.null_replicates",
                format!(
                    "must be in {}..={}, got {}",
                    NULL_REPLICATES.start(),
                    NULL_REPLICATES.end(),
                    v.null_replicates
                ),
            ));
        }
        let unit = |key: &'static str, x: f64| {
            if (0.0..=1.0).contains(&x) { Ok(()) } else { Err(invalid(key, format!("must be in [0, 1], got {x}"))) }
        };
        unit("verdict.p_min", v.p_min)?;
        unit("verdict.max_diverged", v.max_diverged)?;
        unit("verdict.max_pd_share", v.max_pd_share)?;
        for (key, x) in [
            ("verdict.max_clipped", v.max_clipped),
            ("verdict.max_pred_err_B", v.max_pred_err_b),
            ("verdict.max_pred_err_h", v.max_pred_err_h),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                return Err(invalid(key, format!("must be >= 0, got {x}")));
            }
        }
        let noise = self.demos.torque_noise;
        if !(noise.is_finite() && noise >= 0.0) {
            return Err(invalid("demos.torque_noise", format!("must be >= 0, got {noise}")));
        }
        if noise > crate::limits::MAX_MAGNITUDE {
            return Err(invalid(
                "demos.torque_noise",
                format!("{noise:e} rad/s² swamps every movement: use at most 1e6 (the default is 2)"),
            ));
        }
        let b = self.model.b_scale;
        if !(b.is_finite() && b > 0.0) {
            return Err(invalid("model.b_scale", format!("must be a positive number, got {b}")));
        }
        if b != 1.0 && !matches!(self.model.kind, ModelKind::Linear | ModelKind::Weighted) {
            return Err(invalid(
                "model.b_scale",
                "applies to the learned forward models (model.kind = linear | weighted)",
            ));
        }
        if self.model.kind == ModelKind::Gp && self.model.gp.label == GpLabel::Next && self.rollouts.online {
            return Err(invalid(
                "model.gp.label",
                "\"next\" pairs the demonstrations' torques with the next step's acceleration; online runs use \"step\"",
            ));
        }
        if !self.control.feedforward && self.model.kind == ModelKind::Gp {
            return Err(invalid(
                "control.feedforward",
                "the GP controller's signal is an acceleration: PD only needs a forward model",
            ));
        }
        if let Some(p) = &self.control.push {
            let last = self.time.duration - self.time.dt;
            if !(p.t.is_finite() && (0.0..=last).contains(&p.t)) {
                return Err(invalid(
                    "control.push",
                    format!("t = {} is outside [0, {last}] (the last control step)", p.t),
                ));
            }
            if p.torque.len() != dof || !p.torque.iter().all(|x| x.is_finite()) {
                return Err(invalid(
                    "control.push",
                    format!("needs {dof} finite torques (one per joint), got {:?}", p.torque),
                ));
            }
            if self.rollouts.online {
                return Err(invalid(
                    "control.push",
                    "compliance is measured on offline runs (the model must not change)",
                ));
            }
        }
        // Refused here, before any work, rather than by the GPU engine after the main run.
        if let (super::Backend::Gpu, Some(what)) = (self.rollouts.backend, self.control.cpu_only()) {
            return Err(invalid(
                "rollouts.backend",
                format!("the GPU engine does not run {what}: use --backend cpu (or auto)"),
            ));
        }
        Ok(())
    }
}
