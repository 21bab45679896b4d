//! PD gains as written in a config (`demos.gains`, `control.pd_gains`).

use super::{ConfigError, invalid};
use crate::control::JointGains;
use serde::{Deserialize, Serialize};

/// One gain for every joint, or a list with one value per joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PerJoint {
    All(f64),
    Each(Vec<f64>),
}

impl PerJoint {
    /// The values for `dof` joints (a single value is repeated).
    pub fn resolve(&self, dof: usize) -> Vec<f64> {
        match self {
            PerJoint::All(v) => vec![*v; dof],
            PerJoint::Each(v) => v.clone(),
        }
    }

    pub(super) fn check(&self, key: &'static str, dof: usize) -> Result<(), ConfigError> {
        let v = self.resolve(dof);
        if v.len() != dof {
            return Err(invalid(key, format!("need one gain or {dof} (one per joint), got {}", v.len())));
        }
        if v.iter().any(|g| !(g.is_finite() && *g >= 0.0)) {
            return Err(invalid(key, "gains must be >= 0"));
        }
        Ok(())
    }
}

/// PD gains as written in a config: `u_i = q_i·e_qi + qd_i·e_q̇i`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Proportional gains, N·m/rad.
    pub q: PerJoint,
    /// Derivative gains, N·m·s/rad.
    pub qd: PerJoint,
}

impl Gains {
    pub(super) fn resolve(&self, dof: usize) -> JointGains {
        JointGains { q: self.q.resolve(dof), qd: self.qd.resolve(dof) }
    }
}
