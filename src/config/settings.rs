//! Dotted-key settings (`--set KEY=VALUE`, Python's `settings={...}`): one key of the TOML
//! tree and its value, merged onto a configuration like a file, with the same errors.

use super::{Config, ConfigError, merge, one_line};

/// One `KEY=VALUE`: a dotted key of the TOML (`control.pd_gain_scale`) and a TOML value
/// (`1.0`, `true`, `[1, 2]`, `{ q = 5.0, qd = 1.0 }`; a bare word is a string).
#[derive(Clone, Debug, PartialEq)]
pub struct Setting {
    pub key: String,
    pub value: toml::Value,
}

impl Setting {
    /// The setting of `key` (dotted) to `value`.
    pub fn new(key: &str, value: toml::Value) -> Result<Self, ConfigError> {
        if key.split('.').any(|part| part.trim().is_empty()) {
            return Err(ConfigError::Parse(format!("--set {key:?}: the key needs names separated by dots")));
        }
        Ok(Self { key: key.to_string(), value })
    }

    /// The setting of `key` to the JSON value `json` (the Python package's values).
    pub fn from_json(key: &str, json: &str) -> Result<Self, ConfigError> {
        let v: serde_json::Value = serde_json::from_str(json)
            .map_err(|e| ConfigError::Parse(format!("{key}: {}", one_line(&e.to_string()))))?;
        if v.is_null() {
            return Err(ConfigError::Parse(format!("{key}: None is not a value")));
        }
        let value =
            toml::Value::try_from(v).map_err(|e| ConfigError::Parse(format!("{key}: {}", one_line(&e.to_string()))))?;
        Self::new(key, value)
    }

    /// The setting as a one-key table tree (`a.b = v` → `{a: {b: v}}`).
    fn tree(&self) -> toml::Value {
        self.key.rsplit('.').fold(self.value.clone(), |inner, part| {
            let mut t = toml::Table::new();
            t.insert(part.trim().to_string(), inner);
            toml::Value::Table(t)
        })
    }
}

impl std::str::FromStr for Setting {
    type Err = ConfigError;

    /// `KEY=VALUE`; the value is read as TOML, and as a string when it is not TOML.
    fn from_str(text: &str) -> Result<Self, ConfigError> {
        let (key, raw) =
            text.split_once('=').ok_or_else(|| ConfigError::Parse(format!("--set {text:?} is not KEY=VALUE")))?;
        let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
            Ok(mut t) if t.len() == 1 => t.remove("v").unwrap_or_else(|| toml::Value::String(raw.to_string())),
            // A whole number TOML cannot hold is not a string (`seed=18446744073709551615`).
            _ if raw.trim().parse::<i128>().is_ok_and(|v| i64::try_from(v).is_err()) => {
                return Err(ConfigError::Parse(format!(
                    "--set {}: {} is beyond TOML's whole numbers (at most {})",
                    key.trim(),
                    raw.trim(),
                    i64::MAX
                )));
            }
            _ => toml::Value::String(raw.trim().to_string()),
        };
        Self::new(key.trim(), value)
    }
}

impl Config {
    /// Merges `settings` in order (a later one wins) onto this configuration, as a TOML file
    /// with those keys would be merged: unknown keys and wrong types are errors naming the key.
    /// A failed setting changes nothing.
    pub fn set(&mut self, settings: &[Setting]) -> Result<(), ConfigError> {
        let mut c = self.clone();
        for s in settings {
            // One by one so that the error names the setting that broke the tree.
            c = c.with(s).map_err(|reason| ConfigError::Parse(format!("--set {}: {reason}", s.key)))?;
        }
        *self = c;
        Ok(())
    }

    /// This configuration with `setting` merged on, or why it cannot be (one line).
    pub(super) fn with(&self, setting: &Setting) -> Result<Config, String> {
        let mut tree = toml::Value::try_from(self).map_err(|e| one_line(&e.to_string()))?;
        merge(&mut tree, setting.tree());
        tree.try_into().map_err(|e: toml::de::Error| one_line(e.message()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_merge_like_a_file() {
        let mut c = Config::embedded();
        let sets: Vec<Setting> =
            ["control.pd_gain_scale=1.5", "system.kind=pendulum", "seed = 7", "demos.via_noise=[0.1, 0.2]"]
                .iter()
                .map(|s| s.parse().unwrap())
                .collect();
        c.set(&sets).unwrap();
        let file = Config::from_toml_str(
            "seed = 7\n[system]\nkind = \"pendulum\"\n[control]\npd_gain_scale = 1.5\n[demos]\nvia_noise = [0.1, 0.2]\n",
        )
        .unwrap();
        assert_eq!(c, file);
    }

    #[test]
    fn bad_settings_name_the_key() {
        let mut c = Config::embedded();
        for (bad, needle) in [
            ("control.pd_gain=1", "control.pd_gain"),
            ("control.pd=maybe", "control.pd"),
            ("rollouts.n=-1", "rollouts.n"),
        ] {
            let e = c.set(&[bad.parse().unwrap()]).unwrap_err().to_string();
            assert!(e.contains(needle), "{bad}: {e}");
        }
        for bad in ["no-equals", "=1", "a..b=1"] {
            assert!(bad.parse::<Setting>().is_err(), "{bad}");
        }
        assert_eq!(c, Config::embedded(), "a failed setting changes nothing");
    }
}
