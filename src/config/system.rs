//! The checks and the construction of a system table (`[system]`, `model.learned_on`).

use super::{Config, ConfigError, PerJoint, SystemKind, invalid};
use crate::system::{Chain, LinearSystem, Link, MAX_LINKS, RigidBody, System, urdf};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    pub mass: f64,
    pub length: f64,
    #[serde(default)]
    pub damping: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemConfig {
    pub kind: SystemKind,
    /// m/s² (9.81 where a table leaves it out, as `model.learned_on` may).
    #[serde(default = "earth_gravity")]
    pub gravity: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub links: Option<Vec<LinkConfig>>,
    /// The URDF file of `kind = "urdf"`; relative paths are relative to the config file that
    /// names them (to the working directory on the command line).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub urdf: Option<String>,
    /// Rotor inertia added to each joint's `M_ii`, kg·m² (one value or one per joint; URDF
    /// systems only, default 0; MuJoCo's `armature`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub armature: Option<PerJoint>,
    /// Viscous joint damping, N·m·s/rad (one value or one per joint; URDF systems only,
    /// default 0: the file's `<dynamics damping>` is not read; MuJoCo's `damping`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<PerJoint>,
}

pub(super) fn earth_gravity() -> f64 {
    9.81
}

/// The vendored robots (robots/, with their licences), embedded so that the presets need no
/// files beside the binary.
const PANDA_URDF: &str = include_str!("../../robots/panda/panda.urdf");
const UR5_URDF: &str = include_str!("../../robots/ur5/ur5.urdf");

/// The presets' reaching movements: from a start pose, `reach` (rad) to the far via-point and
/// back (`demo::preset_via_points`), inside every joint's range. The Panda starts at its
/// "ready" pose; the UR5 with its upper arm up and forearm level.
const PANDA_MOVE: ([f64; 7], [f64; 7]) =
    ([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785], [0.8, 0.785, 0.3, 0.756, 0.2, 0.329, 0.3]);
const UR5_MOVE: ([f64; 6], [f64; 6]) = ([0.0, -1.57, 1.57, -1.57, -1.57, 0.0], [1.0, 0.67, -0.57, -0.13, 0.3, 0.6]);

/// Makes a relative `system.urdf` (and `model.learned_on.urdf`) relative to `base`, the
/// directory of the config file that names it.
pub fn resolve_paths(config: &mut Config, base: &Path) {
    let tables = std::iter::once(&mut config.system).chain(config.model.learned_on.as_mut());
    for table in tables {
        if let Some(p) = table.urdf.as_mut()
            && Path::new(p.as_str()).is_relative()
        {
            *p = base.join(&*p).display().to_string();
        }
    }
}

impl SystemConfig {
    /// Checks the values of this system and builds it (`key`: where it sits in the config,
    /// `system` or `model.learned_on`; the message names the field).
    pub(super) fn resolve(&self, key: &'static str) -> Result<System, ConfigError> {
        let bad = |reason: String| Err(invalid(key, reason));
        if !self.gravity.is_finite() {
            return bad("gravity must be finite".into());
        }
        let robot = matches!(self.kind, SystemKind::Panda | SystemKind::Ur5 | SystemKind::Urdf);
        match (self.kind, &self.links, &self.urdf) {
            (SystemKind::Chain, None, _) => return bad("kind = \"chain\" needs a list of links".into()),
            (SystemKind::Linear, Some(_), _) => return bad("the linear system has no links".into()),
            (SystemKind::Urdf, _, None) => {
                return bad("kind = \"urdf\" needs urdf = \"PATH\" (the robot's file)".into());
            }
            (k, _, Some(_)) if k != SystemKind::Urdf => {
                return bad(format!("urdf = … needs kind = \"urdf\" (kind is {:?})", k.name()));
            }
            (_, Some(_), _) if robot => return bad("a robot from a URDF has no links table".into()),
            _ => {}
        }
        if !robot && (self.armature.is_some() || self.damping.is_some()) {
            return bad(
                "armature and damping are settings of URDF robots (a chain's links have their own damping)".into()
            );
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
        let g = self.gravity;
        let system = match (&self.links, self.kind) {
            (_, SystemKind::Linear) => System::Linear(LinearSystem::preset()),
            (_, SystemKind::Panda) => {
                System::RigidBody(self.robot(key, PANDA_URDF, "robots/panda/panda.urdf", Some(&PANDA_MOVE))?)
            }
            (_, SystemKind::Ur5) => {
                System::RigidBody(self.robot(key, UR5_URDF, "robots/ur5/ur5.urdf", Some(&UR5_MOVE))?)
            }
            (_, SystemKind::Urdf) => {
                let path = self.urdf.as_deref().unwrap_or_default();
                let text = crate::files::read_text(Path::new(path))
                    .map_err(|e| invalid(key, format!("urdf: cannot read {path}: {e}")))?;
                System::RigidBody(self.robot::<0>(key, &text, path, None)?)
            }
            (Some(links), _) => System::Chain(Chain::new(
                links.iter().map(|l| Link { mass: l.mass, length: l.length, damping: l.damping }).collect(),
                g,
            )),
            (None, SystemKind::Pendulum) => System::Chain(Chain::pendulum(g)),
            (None, SystemKind::DoublePendulum) => System::Chain(Chain::double_pendulum(g)),
            // `Chain` without links is refused above.
            (None, SystemKind::QuadPendulum | SystemKind::Chain) => System::Chain(Chain::quad_pendulum(g)),
        };
        Ok(system)
    }

    /// A URDF robot: the file's text (`path` names it in messages), this table's armature and
    /// damping, and a preset movement `(start, reach)` where one is given.
    fn robot<const D: usize>(
        &self,
        key: &'static str,
        text: &str,
        path: &str,
        movement: Option<&([f64; D], [f64; D])>,
    ) -> Result<RigidBody, ConfigError> {
        let robot = urdf::parse(text, self.gravity).map_err(|e| invalid(key, format!("urdf {path}: {e}")))?;
        let d = robot.dof();
        let per_joint = |what: &str, v: &Option<PerJoint>| -> Result<Vec<f64>, ConfigError> {
            let values = v.as_ref().map_or(vec![0.0; d], |p| p.resolve(d));
            if values.len() != d {
                return Err(invalid(
                    key,
                    format!("{what}: need one value or {d} (one per joint), got {}", values.len()),
                ));
            }
            if let Some(x) = values.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
                return Err(invalid(key, format!("{what} must be >= 0, got {x}")));
            }
            Ok(values)
        };
        let robot =
            robot.with_joint_terms(&per_joint("armature", &self.armature)?, &per_joint("damping", &self.damping)?);
        Ok(match movement {
            Some((start, reach)) => robot.with_movement(start.to_vec(), reach.to_vec()),
            None => robot,
        })
    }

    /// The degrees of freedom this system has (0 where it cannot be built: `validate` says why).
    pub fn dof(&self) -> usize {
        self.resolve("system").map_or(0, |s| s.dof())
    }
}
