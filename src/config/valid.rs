//! The validated configuration: what [`super::Config::validate`] returns.

use super::Config;
use crate::control::JointGains;
use crate::system::System;

/// A configuration that passed [`Config::validate`], with the system built and every
/// system-dependent setting resolved (presets applied). Derefs to the [`Config`] it checked.
#[derive(Clone, Debug)]
pub struct ValidConfig {
    pub(super) config: Config,
    pub(super) system: System,
    pub(super) via_points: Vec<Vec<f64>>,
    pub(super) via_noise: Vec<f64>,
    pub(super) demo_gains: JointGains,
    pub(super) pd_gains: JointGains,
    /// `model.learned_on`: the system the model learns on and its demonstrations' gains.
    pub(super) learned_on: Option<(System, JointGains)>,
}

impl std::ops::Deref for ValidConfig {
    type Target = Config;
    fn deref(&self) -> &Config {
        &self.config
    }
}

impl ValidConfig {
    /// The checked configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The simulated system.
    pub fn system(&self) -> &System {
        &self.system
    }

    /// Via-points of the demonstrations' goal trajectory (P rows of D values, rad).
    pub fn via_points(&self) -> &[Vec<f64>] {
        &self.via_points
    }

    /// Standard deviation (rad) of the noise added to each via-point (P values).
    pub fn via_noise(&self) -> &[f64] {
        &self.via_noise
    }

    /// PD gains of the tracking controller that records the demonstrations.
    pub fn demo_gains(&self) -> &JointGains {
        &self.demo_gains
    }

    /// `model.learned_on`'s system and the gains of its demonstrations' tracking.
    pub fn learned_on(&self) -> Option<(&System, &JointGains)> {
        self.learned_on.as_ref().map(|(s, g)| (s, g))
    }

    /// Gains of the PD backup (used when `control.pd` is on).
    pub fn pd_gains(&self) -> &JointGains {
        &self.pd_gains
    }
}
