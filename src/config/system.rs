//! The checks and the construction of a system table (`[system]`, `model.learned_on`).

use super::{ConfigError, SystemConfig, SystemKind, invalid};
use crate::system::{Chain, LinearSystem, Link, MAX_LINKS, System};

pub(super) fn earth_gravity() -> f64 {
    9.81
}

impl SystemConfig {
    /// Checks the values of this system (`key`: where it sits in the config, `system` or
    /// `model.learned_on`; the message names the field).
    pub(super) fn check(&self, key: &'static str) -> Result<(), ConfigError> {
        let bad = |reason: String| Err(invalid(key, reason));
        if !self.gravity.is_finite() {
            return bad("gravity must be finite".into());
        }
        match (self.kind, &self.links) {
            (SystemKind::Chain, None) => return bad("kind = \"chain\" needs a list of links".into()),
            (SystemKind::Linear, Some(_)) => return bad("the linear system has no links".into()),
            _ => {}
        }
        if let Some(links) = &self.links {
            if links.is_empty() || links.len() > MAX_LINKS {
                return bad(format!("links: need 1 to {MAX_LINKS} links, got {}", links.len()));
            }
            for l in links {
                for (what, v) in [("mass", l.mass), ("length", l.length)] {
                    if !(v.is_finite() && v > 0.0) {
                        return bad(format!("links.{what} must be a positive number, got {v}"));
                    }
                }
                if !(l.damping.is_finite() && l.damping >= 0.0) {
                    return bad(format!("links.damping must be >= 0, got {}", l.damping));
                }
            }
        }
        Ok(())
    }

    /// The degrees of freedom this system has.
    pub fn dof(&self) -> usize {
        match (&self.links, self.kind) {
            (_, SystemKind::Linear) => 2,
            (Some(links), _) => links.len(),
            (_, SystemKind::Pendulum) => 1,
            (_, SystemKind::DoublePendulum) => 2,
            (_, SystemKind::QuadPendulum) => 4,
            (None, SystemKind::Chain) => 0,
        }
    }

    /// The system of values already checked by [`Self::check`].
    pub(super) fn build(&self) -> System {
        let g = self.gravity;
        match (&self.links, self.kind) {
            (_, SystemKind::Linear) => System::Linear(LinearSystem::preset()),
            (Some(links), _) => System::Chain(Chain::new(
                links.iter().map(|l| Link { mass: l.mass, length: l.length, damping: l.damping }).collect(),
                g,
            )),
            (None, SystemKind::Pendulum) => System::Chain(Chain::pendulum(g)),
            (None, SystemKind::DoublePendulum) => System::Chain(Chain::double_pendulum(g)),
            // `Chain` without links is refused by `check`.
            (None, SystemKind::QuadPendulum | SystemKind::Chain) => System::Chain(Chain::quad_pendulum(g)),
        }
    }
}
