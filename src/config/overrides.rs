//! Run settings that override a configuration, named after `batch-eval`'s flags: the command
//! line and the Python package apply them the same way.

use super::{Backend, Config, ConfigError, ModelKind, SystemKind, ViaPoint};
use crate::control::LawKind;

/// What `batch-eval --system … --seed …` (or `batch_eval(…, system=…, seed=…)`) changes;
/// `None` keeps the config's value.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overrides {
    /// A preset system (replaces a described chain).
    pub system: Option<SystemKind>,
    pub demos: Option<usize>,
    pub rollouts: Option<usize>,
    pub model: Option<ModelKind>,
    pub law: Option<LawKind>,
    pub pd: Option<bool>,
    pub clip: Option<bool>,
    pub online: Option<bool>,
    /// Rollouts per online update; only with an online run.
    pub online_batch: Option<usize>,
    pub backend: Option<Backend>,
    pub seed: Option<u64>,
    /// `output.dir`.
    pub out: Option<String>,
    /// Via-points appended to `promp.via`.
    pub via: Vec<ViaPoint>,
}

impl Config {
    /// Applies `o` (the values it sets replace the config's). An online batch size for a run
    /// that is not online is an error, not ignored.
    pub fn apply(&mut self, o: &Overrides) -> Result<(), ConfigError> {
        if let Some(s) = o.system {
            self.system.kind = s;
            self.system.links = None;
        }
        set(&mut self.demos.n, o.demos);
        set(&mut self.rollouts.n, o.rollouts);
        set(&mut self.model.kind, o.model);
        set(&mut self.control.law, o.law);
        set(&mut self.control.pd, o.pd);
        set(&mut self.control.clip, o.clip);
        set(&mut self.rollouts.online, o.online);
        if let Some(b) = o.online_batch {
            if !self.rollouts.online {
                return Err(ConfigError::Invalid {
                    key: "--online-batch",
                    reason: "only applies to online runs: add --online".into(),
                });
            }
            self.rollouts.online_batch = b;
        }
        set(&mut self.rollouts.backend, o.backend);
        set(&mut self.seed, o.seed);
        if let Some(out) = &o.out {
            self.output.dir = out.clone();
        }
        self.promp.via.extend(o.via.iter().cloned());
        Ok(())
    }
}

fn set<T: Copy>(field: &mut T, value: Option<T>) {
    if let Some(v) = value {
        *field = v;
    }
}
