//! The ergonomic flags (`--system`, `--demos`, `--pd`, …) and Python's keyword arguments
//! (`batch_eval(system=…, n_demos=…)`): each is an alias of one config key, defined once in
//! [`ALIASES`]. The command line builds its flags from the table (`cli::aliases`), Python
//! looks its keywords up in it, and `python/promp_rollout/_native.pyi` is generated from it
//! ([`pyi_keywords`], checked by a test). A value given to an alias is merged like
//! `--set KEY=VALUE`, after `--config` and the `--set`s, with the same errors.

use super::{Config, ConfigError, ModelKind, Push, Setting, SystemKind, ViaPoint};
use crate::config::Backend;
use crate::control::LawKind;

/// How an alias reads its value.
#[derive(Clone, Copy, Debug)]
pub enum AliasValue {
    /// One of these names (a string key).
    Name(fn() -> Vec<&'static str>),
    /// A whole number ≥ 0.
    Count,
    /// Any text (a path).
    Text,
    /// On or off: the flag turns it on, `off` (if any) is the flag that turns it off; a bool
    /// in Python.
    Switch { off: Option<&'static str> },
    /// `T:Q1,..[:STD]`, repeatable, appended to `promp.via`; in Python a list of
    /// `(t, q)` or `(t, q, std)`.
    Via,
    /// `T:TAU1,..` (`control.push`); in Python `(t, [tau, …])`.
    Push,
}

/// One alias: a flag of the command line and (optionally) a keyword of Python's
/// `batch_eval`, both setting `key`.
#[derive(Clone, Copy, Debug)]
pub struct Alias {
    /// The long flag without its dashes (`online-batch`).
    pub flag: &'static str,
    /// The keyword of Python's `batch_eval`; `None`: command line only.
    pub python: Option<&'static str>,
    /// The dotted config key it sets.
    pub key: &'static str,
    pub value: AliasValue,
    /// The value's placeholder in `--help` (empty for a switch).
    pub value_name: &'static str,
    /// Flags it cannot be given with.
    pub conflicts: &'static [&'static str],
    pub help: &'static str,
}

fn names<T: Copy>(all: &[T], name: fn(T) -> &'static str) -> Vec<&'static str> {
    all.iter().map(|&v| name(v)).collect()
}

/// A JSON list of numbers.
fn numbers(v: &serde_json::Value) -> Option<Vec<f64>> {
    v.as_array()?.iter().map(serde_json::Value::as_f64).collect()
}

/// Every alias, in `--help` order.
pub const ALIASES: &[Alias] = &[
    Alias {
        flag: "system",
        python: Some("system"),
        key: "system.kind",
        value: AliasValue::Name(|| SystemKind::presets().map(SystemKind::name).collect()),
        value_name: "SYSTEM",
        conflicts: &[],
        help: "The system, a preset (a described chain only via --config or --set; a preset replaces it)",
    },
    Alias {
        flag: "demos",
        python: Some("n_demos"),
        key: "demos.n",
        value: AliasValue::Count,
        value_name: "N",
        conflicts: &["demos-file"],
        help: "Number of demonstrations",
    },
    Alias {
        flag: "demos-file",
        python: None,
        key: "demos.file",
        value: AliasValue::Text,
        value_name: "CSV",
        conflicts: &[],
        help: "Demonstrations from a CSV (`demo,t,q1,dq1,…,u1,…`; dq optional, u needed by learned models and \
               clipping) instead of generated ones; its time grid sets dt and duration; `-`: stdin",
    },
    Alias {
        flag: "promp",
        python: None,
        key: "promp.file",
        value: AliasValue::Text,
        value_name: "JSON",
        conflicts: &[],
        help: "A ProMP written by `fit` instead of fitting one; its time grid must be the run's; `-`: stdin",
    },
    Alias {
        flag: "via",
        python: Some("via"),
        key: "promp.via",
        value: AliasValue::Via,
        value_name: "T:Q1,Q2,..[:STD]",
        conflicts: &[],
        help: "Condition the ProMP on a via-point before executing it: time T (s), one position per joint (rad) \
               and the observation's standard deviation (rad, default 1e-3); repeatable. The metrics and the \
               figure compare against the conditioned distribution",
    },
    Alias {
        flag: "push",
        python: Some("push"),
        key: "control.push",
        value: AliasValue::Push,
        value_name: "T:TAU1,TAU2,..",
        conflicts: &[],
        help: "Push every rollout: an external torque per joint (N·m) over the control step at time T (s), \
               unseen by the controller; reports push_deflection against the reference's",
    },
    Alias {
        flag: "rollouts",
        python: Some("rollouts"),
        key: "rollouts.n",
        value: AliasValue::Count,
        value_name: "N",
        conflicts: &[],
        help: "Number of rollouts",
    },
    Alias {
        flag: "model",
        python: Some("model"),
        key: "model.kind",
        value: AliasValue::Name(|| names(ModelKind::ALL, ModelKind::name)),
        value_name: "MODEL",
        conflicts: &[],
        help: "Dynamics model: analytic (the exact model), linear (global linear regression), weighted (kd-tree \
               weighted linear regression) or gp (GP inverse dynamics, thesis §4.4; clipping does not apply)",
    },
    Alias {
        flag: "law",
        python: Some("law"),
        key: "control.law",
        value: AliasValue::Name(|| names(LawKind::ALL, LawKind::name)),
        value_name: "LAW",
        conflicts: &[],
        help: "Model-based law: continuous (the thesis' law, the model queried at the current state), discrete \
               (the held signal aimed at the ProMP's conditional next-state mean; the analytic model is queried \
               at the mid-step point, learned models at the current state) or plan (the discrete law aimed at \
               each rollout's own ProMP sample, drawn once given its initial state, no motor noise: it also \
               reproduces the correlation across time)",
    },
    Alias {
        flag: "pd",
        python: Some("pd"),
        key: "control.pd",
        value: AliasValue::Switch { off: Some("no-pd") },
        value_name: "",
        conflicts: &[],
        help: "PD backup controller on (thesis §3.1.4)",
    },
    Alias {
        flag: "clip",
        python: Some("clip"),
        key: "control.clip",
        value: AliasValue::Switch { off: Some("no-clip") },
        value_name: "",
        conflicts: &[],
        help: "Rate clipping of the model-based signal on (thesis §3.1.4)",
    },
    Alias {
        flag: "online",
        python: Some("online"),
        key: "rollouts.online",
        value: AliasValue::Switch { off: None },
        value_name: "",
        conflicts: &[],
        help: "Add each batch's observations to the learned model before the next batch",
    },
    Alias {
        flag: "online-batch",
        python: Some("online_batch"),
        key: "rollouts.online_batch",
        value: AliasValue::Count,
        value_name: "N",
        conflicts: &[],
        help: "Rollouts per online batch (only for an online run: an error otherwise)",
    },
    Alias {
        flag: "backend",
        python: Some("backend"),
        key: "rollouts.backend",
        value: AliasValue::Name(|| names(Backend::ALL, Backend::name)),
        value_name: "BACKEND",
        conflicts: &[],
        help: "Rollout engine: cpu (f64, four rollouts per SIMD lane group), cpu-scalar (f64, one rollout at a time: the reference the lanes are checked against), gpu (wgpu, f32), or auto (the GPU on a hardware adapter, else the CPU)",
    },
    Alias {
        flag: "seed",
        python: Some("seed"),
        key: "seed",
        value: AliasValue::Count,
        value_name: "SEED",
        conflicts: &[],
        help: "Seed of every random draw (demonstrations, initial states, motor noise)",
    },
    Alias {
        flag: "out",
        python: None,
        key: "output.dir",
        value: AliasValue::Text,
        value_name: "DIR",
        conflicts: &[],
        help: "Output directory (summary.json, rollouts.csv, distribution.svg)",
    },
];

/// The alias of `--flag`.
pub fn by_flag(flag: &str) -> Option<&'static Alias> {
    ALIASES.iter().find(|a| a.flag == flag)
}

/// The alias of Python's keyword `name`.
pub fn by_python(name: &str) -> Option<&'static Alias> {
    ALIASES.iter().find(|a| a.python == Some(name))
}

/// Python's keywords, comma-separated (for error messages and docs).
pub fn python_keywords() -> String {
    ALIASES.iter().filter_map(|a| a.python).collect::<Vec<_>>().join(", ")
}

/// A value given to an alias: the command line's text, or a Python value as JSON.
#[derive(Clone, Debug, PartialEq)]
pub enum AliasInput {
    Text(String),
    Json(serde_json::Value),
}

impl Alias {
    /// How errors name this alias: `--flag` from the command line, the keyword from Python.
    fn label(&self, input: &AliasInput) -> String {
        match (input, self.python) {
            (AliasInput::Json(_), Some(p)) => p.to_string(),
            _ => format!("--{}", self.flag),
        }
    }

    fn bad(&self, input: &AliasInput, reason: impl std::fmt::Display) -> ConfigError {
        ConfigError::Parse(format!("{}: {reason}", self.label(input)))
    }

    /// The value as a config value. Via-points and a push are parsed by [`Self::via`] and
    /// [`Self::push`] instead (they append to a list, or build a table).
    fn toml(&self, input: &AliasInput) -> Result<toml::Value, ConfigError> {
        use AliasInput::{Json, Text};
        Ok(match (self.value, input) {
            (AliasValue::Name(names), _) => {
                let name = match input {
                    Text(t) => t.as_str(),
                    Json(j) => j.as_str().ok_or_else(|| self.bad(input, "must be a string"))?,
                };
                let names = names();
                if !names.contains(&name) {
                    return Err(self.bad(input, format!("{name:?} is not one of {}", names.join(", "))));
                }
                toml::Value::String(name.to_string())
            }
            (AliasValue::Count, _) => {
                let n = match input {
                    Text(t) => t.trim().parse::<i64>().ok(),
                    Json(j) => j.as_i64(),
                };
                match n {
                    Some(n) if n >= 0 => toml::Value::Integer(n),
                    _ => return Err(self.bad(input, format!("must be a whole number from 0 to {}", i64::MAX))),
                }
            }
            (AliasValue::Text, Text(t)) => toml::Value::String(t.clone()),
            (AliasValue::Text, Json(j)) => {
                toml::Value::String(j.as_str().ok_or_else(|| self.bad(input, "must be a string"))?.to_string())
            }
            (AliasValue::Switch { .. }, Text(t)) => {
                toml::Value::Boolean(t.parse().map_err(|_| self.bad(input, "must be true or false"))?)
            }
            (AliasValue::Switch { .. }, Json(j)) => {
                toml::Value::Boolean(j.as_bool().ok_or_else(|| self.bad(input, "must be True or False"))?)
            }
            (AliasValue::Via | AliasValue::Push, _) => {
                return Err(self.bad(input, "is a via-point or a push, not a single value"));
            }
        })
    }

    fn via(&self, input: &AliasInput) -> Result<Vec<ViaPoint>, ConfigError> {
        match input {
            AliasInput::Text(t) => Ok(vec![t.parse().map_err(|e: String| self.bad(input, e))?]),
            AliasInput::Json(j) => {
                let shape = "each via-point is (t, q) or (t, q, std)";
                let points = j.as_array().ok_or_else(|| self.bad(input, format!("a list of via-points: {shape}")))?;
                points
                    .iter()
                    .map(|p| {
                        let parts = p.as_array().filter(|p| (2..=3).contains(&p.len()));
                        let parts = parts.ok_or_else(|| self.bad(input, shape))?;
                        let t = parts[0].as_f64();
                        let q: Option<Vec<f64>> = numbers(&parts[1]);
                        let std = parts.get(2).map_or(Some(ViaPoint::DEFAULT_STD), serde_json::Value::as_f64);
                        match (t, q, std) {
                            (Some(t), Some(q), Some(std)) => Ok(ViaPoint { t, q, std }),
                            _ => Err(self.bad(input, shape)),
                        }
                    })
                    .collect()
            }
        }
    }

    fn push(&self, input: &AliasInput) -> Result<Push, ConfigError> {
        match input {
            AliasInput::Text(t) => t.parse().map_err(|e: String| self.bad(input, e)),
            AliasInput::Json(j) => {
                let shape = "a push is (t, [tau, …])";
                let parts = j.as_array().filter(|p| p.len() == 2).ok_or_else(|| self.bad(input, shape))?;
                let torque: Option<Vec<f64>> = numbers(&parts[1]);
                match (parts[0].as_f64(), torque) {
                    (Some(t), Some(torque)) => Ok(Push { t, torque }),
                    _ => Err(self.bad(input, shape)),
                }
            }
        }
    }
}

impl Config {
    /// Applies alias values in order, each merged like `--set KEY=VALUE` (unknown values and
    /// wrong types are errors naming the flag or keyword). Via-points are appended to
    /// `promp.via`; a preset system replaces a described chain; an online batch size for a run
    /// that is not online is an error, not ignored. A failed alias changes nothing.
    pub fn apply_aliases(&mut self, given: &[(&Alias, AliasInput)]) -> Result<(), ConfigError> {
        let mut c = self.clone();
        for (alias, input) in given {
            match alias.value {
                AliasValue::Via => c.promp.via.extend(alias.via(input)?),
                AliasValue::Push => c.control.push = Some(alias.push(input)?),
                _ => {
                    let setting = Setting::new(alias.key, alias.toml(input)?)?;
                    c = c.with(&setting).map_err(|e| alias.bad(input, e))?;
                    if alias.key == "system.kind" {
                        c.system.links = None;
                    }
                }
            }
        }
        if !c.rollouts.online
            && let Some((alias, input)) = given.iter().find(|(a, _)| a.key == "rollouts.online_batch")
        {
            let hint = if matches!(input, AliasInput::Text(_)) { "add --online" } else { "add online=True" };
            return Err(alias.bad(input, format!("only applies to online runs: {hint}")));
        }
        *self = c;
        Ok(())
    }
}

/// The keyword parameters of `batch_eval` in `_native.pyi`, one per line, generated from
/// [`ALIASES`].
pub fn pyi_keywords() -> String {
    let mut s = String::new();
    for a in ALIASES {
        let Some(name) = a.python else { continue };
        let ty = match a.value {
            AliasValue::Name(_) | AliasValue::Text => "str",
            AliasValue::Count => "int",
            AliasValue::Switch { .. } => "bool",
            AliasValue::Via => "Sequence[Union[Tuple[float, Sequence[float]], Tuple[float, Sequence[float], float]]]",
            AliasValue::Push => "Tuple[float, Sequence[float]]",
        };
        s.push_str(&format!("    {name}: {ty} = ...,\n"));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(flag: &str, v: &str) -> (&'static Alias, AliasInput) {
        (by_flag(flag).unwrap(), AliasInput::Text(v.into()))
    }

    #[test]
    fn aliases_set_their_keys_like_settings() {
        let mut c = Config::embedded();
        c.apply_aliases(&[
            text("system", "pendulum"),
            text("rollouts", "50"),
            text("pd", "false"),
            text("via", "1:0.5"),
            text("via", "2:0.1:0.01"),
            (by_python("seed").unwrap(), AliasInput::Json(9.into())),
        ])
        .unwrap();
        let mut want = Config::embedded();
        want.set(&["system.kind=pendulum", "rollouts.n=50", "control.pd=false", "seed=9"].map(|s| s.parse().unwrap()))
            .unwrap();
        want.promp.via =
            vec![ViaPoint { t: 1.0, q: vec![0.5], std: 1e-3 }, ViaPoint { t: 2.0, q: vec![0.1], std: 0.01 }];
        assert_eq!(c, want);
    }

    #[test]
    fn bad_values_name_the_flag_or_keyword_and_change_nothing() {
        let mut c = Config::embedded();
        for (given, needle) in [
            (text("system", "quad"), "--system: \"quad\" is not one of"),
            (text("rollouts", "-1"), "--rollouts: must be a whole number"),
            (text("online-batch", "4"), "--online-batch: only applies to online runs: add --online"),
            ((by_python("pd").unwrap(), AliasInput::Json("yes".into())), "pd: must be True or False"),
            ((by_python("via").unwrap(), AliasInput::Json(serde_json::json!([[1.0]]))), "via: each via-point"),
        ] {
            let e = c.apply_aliases(&[given]).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
        assert_eq!(c, Config::embedded());
    }

    #[test]
    fn every_alias_names_a_key_of_the_default() {
        let tree = toml::Value::try_from(Config::embedded()).unwrap();
        for a in ALIASES {
            // Optional keys (absent from the default) must still be fields: set them, on an
            // online run (which `--online-batch` needs).
            let mut c = Config::embedded();
            c.rollouts.online = true;
            let sample = match a.value {
                AliasValue::Name(n) => AliasInput::Text(n()[0].to_string()),
                AliasValue::Count => AliasInput::Text("1".into()),
                AliasValue::Text => AliasInput::Text("x".into()),
                AliasValue::Switch { .. } => AliasInput::Text("true".into()),
                AliasValue::Via => AliasInput::Text("1:0.1,0.2".into()),
                AliasValue::Push => AliasInput::Text("1:0.1,0.2".into()),
            };
            let first = a.key.split('.').next().unwrap();
            assert!(tree.get(first).is_some(), "{}", a.key);
            c.apply_aliases(&[(a, sample)]).unwrap_or_else(|e| panic!("{}: {e}", a.flag));
        }
    }

    /// `_native.pyi`'s keyword block is generated: `PROMP_BLESS=1 cargo test` rewrites it.
    #[test]
    fn pyi_lists_the_aliases() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/python/promp_rollout/_native.pyi");
        let text = std::fs::read_to_string(path).unwrap();
        let (begin, end) = ("    # aliases: begin (generated from src/config/aliases.rs)\n", "    # aliases: end\n");
        let (head, rest) = text.split_once(begin).expect("begin marker");
        let (_, tail) = rest.split_once(end).expect("end marker");
        let want = format!("{head}{begin}{}{end}{tail}", pyi_keywords());
        if std::env::var_os("PROMP_BLESS").is_some() {
            std::fs::write(path, &want).unwrap();
            return;
        }
        assert!(text == want, "_native.pyi is stale: run PROMP_BLESS=1 cargo test pyi_lists_the_aliases");
    }
}
