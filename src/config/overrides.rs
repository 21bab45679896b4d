//! Run settings that override a configuration, named after `batch-eval`'s flags: the command
//! line and the Python package apply them the same way; and configurations given as JSON
//! (the Python package's dicts).

use super::{Backend, Config, ConfigError, DEFAULT_TOML, ModelKind, SystemKind, ViaPoint, merge, one_line};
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
    /// Parses a JSON object shaped like the TOML (`{"system": {"kind": "pendulum"}, "seed": 3}`)
    /// merged onto the embedded default. Does not validate. `null` is not a value here.
    pub fn from_json_str(text: &str) -> Result<Self, ConfigError> {
        let json: serde_json::Value =
            serde_json::from_str(text).map_err(|e| ConfigError::Parse(one_line(&e.to_string())))?;
        if !json.is_object() {
            return Err(ConfigError::Parse("a config must be a table (a dict) of sections".into()));
        }
        let user = toml::Value::try_from(json).map_err(|e| ConfigError::Parse(one_line(&e.to_string())))?;
        let mut base: toml::Value =
            toml::from_str(DEFAULT_TOML).map_err(|e| ConfigError::Parse(format!("embedded default: {e}")))?;
        merge(&mut base, user);
        base.try_into().map_err(|e: toml::de::Error| ConfigError::Parse(one_line(&e.to_string())))
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_configs_merge_like_toml() {
        let j = Config::from_json_str(r#"{"system": {"kind": "pendulum"}, "rollouts": {"n": 50}, "seed": 3}"#).unwrap();
        let t = Config::from_toml_str("seed = 3\n[system]\nkind = \"pendulum\"\n[rollouts]\nn = 50\n").unwrap();
        assert_eq!(j, t);
        for bad in [r#"[1]"#, r#"{"rollouts": {"count": 5}}"#, r#"{"seed": null}"#, "{"] {
            assert!(Config::from_json_str(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn overrides_replace_only_what_they_set() {
        let mut c = Config::embedded();
        c.apply(&Overrides { seed: Some(9), pd: Some(false), ..Default::default() }).unwrap();
        let mut want = Config::embedded();
        (want.seed, want.control.pd) = (9, false);
        assert_eq!(c, want);
        let e = c.apply(&Overrides { online_batch: Some(4), ..Default::default() }).unwrap_err();
        assert!(matches!(e, ConfigError::Invalid { key: "--online-batch", .. }));
    }
}
