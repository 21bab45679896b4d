//! Run configuration: parse and validate, nothing else.
//!
//! A user file is merged key by key onto the embedded `configs/default.toml`, then
//! deserialised with unknown keys rejected, so the default file is the single source of
//! default values. [`Config::validate`] checks every value and returns a [`ValidConfig`] with
//! the system built and the system-dependent settings (via-points, gains) resolved: their
//! presets live with the modules that own them ([`crate::system::Chain`]'s pendulum presets,
//! [`crate::demo::preset_via_points`], [`crate::demo::tracking_gains`]).

use crate::control::{ClipMode, LawKind, PdGainMode, PdReference};
use crate::demo;
use crate::limits::{MAX_STEPS, MAX_SUBSTEPS};
use crate::model::regression::RegressionConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The embedded default configuration (`configs/default.toml`).
pub const DEFAULT_TOML: &str = include_str!("../../configs/default.toml");

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConfigError {
    #[error("cannot read config {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("invalid config: {0}")]
    Parse(String),
    #[error("invalid config value {key}: {reason}")]
    Invalid { key: &'static str, reason: String },
}

/// The largest via-point position accepted (rad; m on the linear system): 160 turns of a
/// joint, far beyond any movement, and far below where the spline or the Gaussian
/// conditioning would overflow (a via-point at 1e308 made them non-finite and the message
/// blamed the system).
pub const MAX_POSITION: f64 = 1e3;

fn invalid(key: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid { key, reason: reason.into() }
}

/// The simulated system (`system.kind`, `--system`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SystemKind {
    /// The 2-DoF linear system.
    Linear,
    /// One rod, 0.2 kg, 0.5 m.
    Pendulum,
    /// Two rods, 1 kg, 1 m each.
    DoublePendulum,
    /// Four rods, 1 kg, 1 m each.
    QuadPendulum,
    /// A user-described chain (`system.links`; config files only).
    Chain,
    /// The Franka Emika Panda's 7 arm joints (robots/panda, from its URDF; the hand removed).
    Panda,
    /// The Universal Robots UR5's 6 joints (robots/ur5, from its URDF).
    Ur5,
    /// A robot read from a URDF file (`system.urdf`).
    Urdf,
}

crate::names::names!(SystemKind {
    Linear => "linear",
    Pendulum => "pendulum",
    DoublePendulum => "double-pendulum",
    QuadPendulum => "quad-pendulum",
    Chain => "chain",
    Panda => "panda",
    Ur5 => "ur5",
    Urdf => "urdf",
});

impl SystemKind {
    /// The presets (every kind but a described chain or URDF).
    pub fn presets() -> impl Iterator<Item = SystemKind> {
        Self::ALL.iter().copied().filter(|k| !matches!(k, SystemKind::Chain | SystemKind::Urdf))
    }
}

/// The dynamics model (`model.kind`, `--model`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// The system's own dynamics.
    Analytic,
    /// Global linear regression.
    Linear,
    /// kd-tree weighted linear regression.
    Weighted,
    /// GP inverse dynamics, the thesis' reference method (§4.4; no clipping).
    Gp,
}

crate::names::names!(ModelKind {
    Analytic => "analytic",
    Linear => "linear",
    Weighted => "weighted",
    Gp => "gp",
});

/// The rollout engine (`rollouts.backend`, `--backend`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The CPU engine (f64), four rollouts per SIMD integration ("cpu-f64x4").
    Cpu,
    /// The CPU engine (f64), one rollout at a time ("cpu-f64"): the reference the lane engine
    /// equals bit for bit.
    CpuScalar,
    /// The GPU engine (wgpu, f32); no adapter is an error.
    Gpu,
    /// The GPU engine on a hardware GPU, else the CPU engine.
    Auto,
}

crate::names::names!(Backend { Cpu => "cpu", CpuScalar => "cpu-scalar", Gpu => "gpu", Auto => "auto" });

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeConfig {
    /// Movement duration, s.
    pub duration: f64,
    /// Control step, s.
    pub dt: f64,
    /// RK4 substeps per control step.
    pub substeps: usize,
}

impl TimeConfig {
    /// Number of time steps `T = round(duration / dt) + 1` (docs/math.md §1).
    ///
    /// Saturates instead of overflowing; [`Config::validate`] refuses more than
    /// [`limits::MAX_STEPS`](crate::limits::MAX_STEPS).
    pub fn steps(&self) -> usize {
        ((self.duration / self.dt).round() as usize).saturating_add(1)
    }

    /// `t_k = k·dt` for k = 0..T.
    pub fn times(&self) -> Vec<f64> {
        (0..self.steps()).map(|k| k as f64 * self.dt).collect()
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoConfig {
    pub n: usize,
    /// A demonstration CSV to use instead of generated demonstrations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub via_points: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub via_noise: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains: Option<Gains>,
    /// Standard deviation of the white torque noise added to the tracking signal of the
    /// demonstrations (recorded in their `u`), per joint as this many rad/s² times the joint's
    /// effective inertia ([`demo::effective_inertia`]): it excites the demonstrations so that
    /// `B` can be identified (docs/verdict.md).
    pub torque_noise: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrompConfig {
    pub basis: usize,
    pub width: f64,
    pub ridge: f64,
    pub obs_noise: f64,
    /// A ProMP JSON written by `fit` to use instead of fitting one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// Via-points the ProMP is conditioned on before execution, in order (`--via`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub via: Vec<ViaPoint>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub kind: ModelKind,
    pub neighbours: usize,
    pub qdot_prior_var: f64,
    pub prior_var: f64,
    pub pinv_rcond: f64,
    pub position_prior: PositionPrior,
    /// Multiplier of a learned forward model's `B` (and `1/b_scale` of `B⁺`): 1 is the model
    /// as learned; 0.5 is the verdict's negative control of a model with a wrong `B`.
    pub b_scale: f64,
    /// Another system whose demonstrations (same via-points, noise and seed, its own tracking
    /// gains) the model and the clip limits learn from, while the ProMP is the run's system's:
    /// a model of another robot (the verdict's negative control; model mismatch studies).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned_on: Option<SystemConfig>,
    /// The GP inverse dynamics (`model.kind = "gp"`).
    pub gp: crate::model::gp::GpConfig,
}

/// The prior mean of a learned model's position rows (`model.position_prior`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PositionPrior {
    /// `e_{q̇_i}`: `d/dt q_i = q̇_i` (thesis §3.1.2).
    Velocity,
    /// `e_{q̇_i} + dt/2 · θ_{q̈_i}`: consistent with the forward-difference label.
    StepAverage,
}

impl ModelConfig {
    /// The regression hyper-parameters for samples recorded at step `dt`.
    pub fn regression(&self, dt: f64) -> RegressionConfig {
        RegressionConfig {
            neighbours: self.neighbours,
            qdot_prior_var: self.qdot_prior_var,
            prior_var: self.prior_var,
            pinv_rcond: self.pinv_rcond,
            position_prior_step: match self.position_prior {
                PositionPrior::Velocity => 0.0,
                PositionPrior::StepAverage => dt,
            },
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    pub law: LawKind,
    pub pd: bool,
    pub pd_reference: PdReference,
    /// Fixed gains, or gains scheduled by the model's uncertainty and the ProMP's spread.
    pub pd_gain_mode: PdGainMode,
    pub clip: bool,
    pub clip_quantile: f64,
    /// Multiplier of the quantile rate limit.
    pub clip_scale: f64,
    /// What the rate limit applies to.
    pub clip_mode: ClipMode,
    /// PD backup gains as a multiple of the demonstrations' tracking gains (when `pd_gains`
    /// is not given).
    pub pd_gain_scale: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pd_gains: Option<Gains>,
    /// Apply the model-based signal; `false` leaves the PD backup (and the motor noise) alone
    /// on the robot: the verdict's "PD only" negative control.
    pub feedforward: bool,
    /// An external torque pulse, unseen by the controller, to measure compliance (`--push`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub push: Option<Push>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RolloutConfig {
    pub n: usize,
    pub online: bool,
    pub online_batch: usize,
    /// Exploration of online runs: white torque noise added to every rollout's applied signal
    /// (and recorded in its samples), sd per joint = this many rad/s² × the joint's effective
    /// inertia, as `demos.torque_noise` excites the demonstrations (docs/controller.md).
    pub online_excitation: f64,
    pub backend: Backend,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    pub dir: String,
    pub csv_rollouts: usize,
    pub figure_rollouts: usize,
}

/// A whole `batch-eval` configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub seed: u64,
    pub system: SystemConfig,
    pub time: TimeConfig,
    pub demos: DemoConfig,
    pub promp: PrompConfig,
    pub model: ModelConfig,
    pub control: ControlConfig,
    pub rollouts: RolloutConfig,
    pub output: OutputConfig,
    pub verdict: VerdictConfig,
}

/// Deep-merges `over` onto `base` (tables key by key; anything else replaces).
fn merge(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

impl Config {
    /// The embedded default, validated.
    pub fn embedded() -> Self {
        // Invariant: the embedded file is checked by a unit test and cannot change at run time.
        Self::from_toml_str("").expect("embedded default config is valid")
    }

    /// Parses `text` merged onto the embedded default. Does not validate.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let user: toml::Value = toml::from_str(text).map_err(|e| ConfigError::Parse(one_line(&e.to_string())))?;
        Self::onto_default(user)
    }

    /// Parses a JSON object shaped like the TOML (`{"system": {"kind": "pendulum"}, "seed": 3}`)
    /// merged onto the embedded default. Does not validate. `null` is not a value here.
    pub fn from_json_str(text: &str) -> Result<Self, ConfigError> {
        let json: serde_json::Value =
            serde_json::from_str(text).map_err(|e| ConfigError::Parse(one_line(&e.to_string())))?;
        if !json.is_object() {
            return Err(ConfigError::Parse("a config must be a table (a dict) of sections".into()));
        }
        Self::onto_default(toml::Value::try_from(json).map_err(|e| ConfigError::Parse(one_line(&e.to_string())))?)
    }

    /// `user` merged key by key onto the embedded default, unknown keys rejected.
    fn onto_default(user: toml::Value) -> Result<Self, ConfigError> {
        let mut base: toml::Value =
            toml::from_str(DEFAULT_TOML).map_err(|e| ConfigError::Parse(format!("embedded default: {e}")))?;
        merge(&mut base, user);
        base.try_into().map_err(|e: toml::de::Error| ConfigError::Parse(one_line(&e.to_string())))
    }

    /// Reads a TOML file (`-`: stdin) merged onto the embedded default. Does not validate.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = crate::files::read_text(path)
            .map_err(|e| ConfigError::Read { path: path.display().to_string(), reason: e.to_string() })?;
        let mut config = Self::from_toml_str(&text).map_err(|e| match e {
            ConfigError::Parse(m) => ConfigError::Parse(format!("{}: {m}", path.display())),
            other => other,
        })?;
        if let Some(dir) = path.parent().filter(|_| path != Path::new("-")) {
            system::resolve_paths(&mut config, dir);
        }
        Ok(config)
    }

    /// The system as output names it: the preset's name, or `chain of N links`.
    pub fn system_label(&self) -> String {
        if let (Some(path), SystemKind::Urdf) = (&self.system.urdf, self.system.kind) {
            return format!("URDF {path}");
        }
        match (&self.system.links, self.system.kind) {
            (Some(links), kind) if kind != SystemKind::Linear => {
                let n = links.len();
                format!("chain of {n} link{}", if n == 1 { "" } else { "s" })
            }
            (_, kind) => kind.name().to_string(),
        }
    }

    /// The system's degrees of freedom implied by the configuration.
    pub fn dof(&self) -> usize {
        self.system.dof()
    }

    /// Checks every value a run depends on (the first violation is reported) and resolves
    /// the system-dependent settings.
    pub fn validate(&self) -> Result<ValidConfig, ConfigError> {
        let positive = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(key, format!("must be a positive number, got {v}")))
            }
        };
        let system = self.system.resolve("system")?;
        let d = system.dof();
        let learned_on_system = match &self.model.learned_on {
            Some(other) => Some(other.resolve("model.learned_on")?),
            None => None,
        };
        if let Some(other_system) = &learned_on_system {
            if self.demos.file.is_some() || self.model.kind == ModelKind::Analytic {
                return Err(invalid(
                    "model.learned_on",
                    "needs a learned model (--model linear|weighted|gp) and generated demonstrations (no demos.file)",
                ));
            }
            if other_system.dof() != d {
                return Err(invalid(
                    "model.learned_on",
                    format!("a system of {} joints, the run's has {d}", other_system.dof()),
                ));
            }
        }
        positive("time.duration", self.time.duration)?;
        positive("time.dt", self.time.dt)?;
        if self.time.dt > self.time.duration {
            return Err(invalid("time.dt", "must not exceed time.duration"));
        }
        if self.time.substeps == 0 {
            return Err(invalid("time.substeps", "must be at least 1"));
        }
        if self.time.substeps > MAX_SUBSTEPS {
            return Err(invalid("time.substeps", format!("at most {MAX_SUBSTEPS}, got {}", self.time.substeps)));
        }
        // Checked before `steps()` is used: `duration / dt` may be far beyond any usize.
        let ratio = self.time.duration / self.time.dt;
        if ratio.is_nan() || ratio.round() >= MAX_STEPS as f64 {
            return Err(invalid(
                "time.dt",
                format!("time.duration / time.dt = {ratio:.3e} steps per rollout, at most {MAX_STEPS}"),
            ));
        }
        if self.demos.n == 0 {
            return Err(invalid("demos.n", "need at least 1 demonstration"));
        }
        if self.demos.n > u32::MAX as usize {
            return Err(invalid("demos.n", "at most 2³² − 1 demonstrations"));
        }
        let (preset_via, preset_noise) = demo::preset_via_points(&system);
        let via = self.demos.via_points.as_ref().unwrap_or(&preset_via);
        let noise = self.demos.via_noise.as_ref().unwrap_or(&preset_noise);
        if via.len() < 2 {
            return Err(invalid("demos.via_points", "need at least 2 via-points"));
        }
        if let Some(row) = via.iter().find(|r| r.len() != d) {
            return Err(invalid(
                "demos.via_points",
                format!("each via-point needs {d} values (one per joint), got {}", row.len()),
            ));
        }
        if via.iter().flatten().any(|v| !v.is_finite()) {
            return Err(invalid("demos.via_points", "must be finite"));
        }
        if let Some(v) = via.iter().flatten().find(|v| v.abs() > MAX_POSITION) {
            return Err(invalid(
                "demos.via_points",
                format!("{v} is not a position to track (at most ±{MAX_POSITION:e} rad, or m on the linear system)"),
            ));
        }
        if noise.len() != via.len() {
            return Err(invalid(
                "demos.via_noise",
                format!("need one value per via-point ({}), got {}", via.len(), noise.len()),
            ));
        }
        if noise.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
            return Err(invalid("demos.via_noise", "standard deviations must be >= 0"));
        }
        for (key, g) in [("demos.gains", &self.demos.gains), ("control.pd_gains", &self.control.pd_gains)] {
            if let Some(g) = g {
                g.q.check(key, d)?;
                g.qd.check(key, d)?;
            }
        }
        if self.promp.basis < 2 {
            return Err(invalid("promp.basis", "need at least 2 basis functions"));
        }
        positive("promp.width", self.promp.width)?;
        if !(self.promp.ridge.is_finite() && self.promp.ridge >= 0.0) {
            return Err(invalid("promp.ridge", "must be >= 0"));
        }
        if !(self.promp.obs_noise.is_finite() && self.promp.obs_noise >= 0.0) {
            return Err(invalid("promp.obs_noise", "must be >= 0"));
        }
        for (i, v) in self.promp.via.iter().enumerate() {
            let dof = d;
            if !(v.t.is_finite() && (0.0..=self.time.duration).contains(&v.t)) {
                return Err(invalid(
                    "promp.via",
                    format!("via-point {}: t = {} is outside [0, {}]", i + 1, v.t, self.time.duration),
                ));
            }
            if v.q.len() != dof || !v.q.iter().all(|x| x.is_finite() && x.abs() <= MAX_POSITION) {
                return Err(invalid(
                    "promp.via",
                    format!("via-point {}: needs {dof} positions within ±{MAX_POSITION:e}, got {:?}", i + 1, v.q),
                ));
            }
            if !(v.std.is_finite() && v.std >= 0.0) {
                return Err(invalid("promp.via", format!("via-point {}: std must be >= 0", i + 1)));
            }
        }
        if self.model.neighbours == 0 {
            return Err(invalid("model.neighbours", "must be at least 1"));
        }
        positive("model.qdot_prior_var", self.model.qdot_prior_var)?;
        positive("model.prior_var", self.model.prior_var)?;
        if !(self.model.pinv_rcond.is_finite() && (0.0..1.0).contains(&self.model.pinv_rcond)) {
            return Err(invalid("model.pinv_rcond", "must be in [0, 1)"));
        }
        if !(self.control.clip_quantile > 0.0 && self.control.clip_quantile <= 1.0) {
            return Err(invalid("control.clip_quantile", "must be in (0, 1]"));
        }
        positive("control.clip_scale", self.control.clip_scale)?;
        if !(self.control.pd_gain_scale.is_finite() && self.control.pd_gain_scale >= 0.0) {
            return Err(invalid("control.pd_gain_scale", "must be >= 0"));
        }
        if self.rollouts.n == 0 {
            return Err(invalid("rollouts.n", "need at least 1 rollout"));
        }
        if self.rollouts.n > u32::MAX as usize {
            return Err(invalid("rollouts.n", "at most 2³² − 1 rollouts"));
        }
        if !(self.rollouts.online_excitation.is_finite() && self.rollouts.online_excitation >= 0.0) {
            return Err(invalid("rollouts.online_excitation", "must be >= 0"));
        }
        if self.rollouts.online_batch == 0 {
            return Err(invalid("rollouts.online_batch", "must be at least 1"));
        }
        if self.model.kind == ModelKind::Gp {
            self.model.gp.validate().map_err(|e| invalid("model.gp", e.to_string()))?;
            if self.control.clip {
                return Err(invalid(
                    "control.clip",
                    "not available with model.kind = \"gp\": the rate limit is a torque, the GP controller's signal an acceleration (turn it off: --no-clip, or --set control.clip=false)",
                ));
            }
        }
        if self.rollouts.online && self.model.kind == ModelKind::Analytic {
            return Err(invalid("rollouts.online", "online learning needs a learned model (--model linear|weighted)"));
        }
        if self.output.dir.is_empty() {
            return Err(invalid("output.dir", "must not be empty"));
        }
        self.check_verdict_settings(d)?;
        let demo_gains = match &self.demos.gains {
            Some(g) => g.resolve(d),
            None => demo::tracking_gains(&system, self.time.dt, via),
        };
        let learned_on = learned_on_system.map(|other| {
            let gains = match &self.demos.gains {
                Some(g) => g.resolve(d),
                None => demo::tracking_gains(&other, self.time.dt, via),
            };
            (other, gains)
        });
        let pd_gains = match &self.control.pd_gains {
            Some(g) => g.resolve(d),
            None => demo_gains.scaled(self.control.pd_gain_scale),
        };
        Ok(ValidConfig {
            config: self.clone(),
            system,
            via_points: via.clone(),
            via_noise: noise.clone(),
            demo_gains,
            pd_gains,
            learned_on,
        })
    }
}

pub mod aliases;
mod gains;
mod settings;
mod system;
mod valid;
mod verdict;
mod via;
pub use aliases::{ALIASES, Alias, AliasInput, AliasValue};
pub use gains::{Gains, PerJoint};
pub use settings::Setting;
pub use system::{LinkConfig, SystemConfig, resolve_paths};
pub use valid::ValidConfig;
pub use verdict::{Push, VerdictConfig};
pub use via::ViaPoint;

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests;
