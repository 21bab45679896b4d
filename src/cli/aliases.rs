//! The commands' ergonomic flags, generated from [`crate::config::ALIASES`]: a command
//! flattens [`Aliases<S>`] with the set `S` of flags it takes.

use crate::config::{ALIASES, Alias, AliasInput, AliasValue, Config};
use clap::builder::PossibleValuesParser;
use clap::{Arg, ArgAction, ArgMatches, Command, FromArgMatches};
use std::marker::PhantomData;

/// Which flags of the table a command takes.
pub trait AliasSet {
    /// The flags, by [`Alias::flag`]; `None`: every alias of the table.
    const FLAGS: Option<&'static [&'static str]>;
    /// The default `--help` shows for `--flag` where the command's own differs from the
    /// embedded config's.
    fn default_of(_flag: &str) -> Option<&'static str> {
        None
    }
}

/// `batch-eval`: every alias (a new row of the table is a new flag of `batch-eval`).
pub struct RunFlags;
impl AliasSet for RunFlags {
    const FLAGS: Option<&'static [&'static str]> = None;
}

/// `demos`: the system and the seed.
pub struct SystemSeedFlags;
impl AliasSet for SystemSeedFlags {
    const FLAGS: Option<&'static [&'static str]> = Some(&["system", "seed"]);
}

/// `bench`: the system and the seed, with bench's own default system.
pub struct BenchFlags;
impl AliasSet for BenchFlags {
    const FLAGS: Option<&'static [&'static str]> = SystemSeedFlags::FLAGS;
    fn default_of(flag: &str) -> Option<&'static str> {
        (flag == "system").then(|| crate::bench::BENCH_SYSTEM.name())
    }
}

/// `simulate`: the system.
pub struct SystemFlags;
impl AliasSet for SystemFlags {
    const FLAGS: Option<&'static [&'static str]> = Some(&["system"]);
}

/// The alias values given on the command line, in table order (a repeated `--via` in the
/// order given); [`crate::config::Config::apply_aliases`] merges them.
pub struct Aliases<S> {
    pub given: Vec<(&'static Alias, AliasInput)>,
    set: PhantomData<S>,
}

impl<S> Aliases<S> {
    /// Whether `--flag` was given.
    pub fn has(&self, flag: &str) -> bool {
        self.given.iter().any(|(a, _)| a.flag == flag)
    }
}

fn aliases<S: AliasSet>() -> impl Iterator<Item = &'static Alias> {
    ALIASES.iter().filter(|a| S::FLAGS.is_none_or(|flags| flags.contains(&a.flag)))
}

/// The embedded default (configs/default.toml) as a TOML tree: what `--help` shows as each
/// flag's default, read when the help is built so that it cannot drift from the file.
fn defaults() -> Option<toml::Value> {
    toml::Value::try_from(Config::embedded()).ok()
}

/// A number as `--help` shows it: `1e-7` rather than Rust's `0.0000001`.
pub fn shown_number(v: f64) -> String {
    if v != 0.0 && v.abs() < 1e-2 { format!("{v:e}") } else { v.to_string() }
}

/// The value of the dotted `key` in `tree` as `--help` shows it; `None` where the key has no
/// default (`demos.file`, `control.push`) or an empty list (`promp.via`).
fn shown_default(tree: &toml::Value, key: &str) -> Option<String> {
    let v = key.split('.').try_fold(tree, |v, k| v.get(k))?;
    Some(match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Boolean(b) => (if *b { "on" } else { "off" }).to_string(),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => shown_number(*f),
        toml::Value::Array(a) if a.is_empty() => return None,
        other => other.to_string(),
    })
}

/// `help`, then `[default: …]` with the embedded default of `key` (as clap shows its own).
pub fn with_default(help: &str, key: &str) -> String {
    match defaults().as_ref().and_then(|t| shown_default(t, key)) {
        Some(d) => format!("{help} [default: {d}]"),
        None => help.to_string(),
    }
}

fn help<S: AliasSet>(a: &Alias, tree: Option<&toml::Value>) -> String {
    let default = S::default_of(a.flag).map(str::to_string).or_else(|| tree.and_then(|t| shown_default(t, a.key)));
    match default {
        Some(d) => format!("{} [{}] [default: {d}]", a.help, a.key),
        None => format!("{} [{}]", a.help, a.key),
    }
}

impl<S: AliasSet> clap::Args for Aliases<S> {
    fn augment_args(mut cmd: Command) -> Command {
        let tree = defaults();
        for a in aliases::<S>() {
            let arg = Arg::new(a.flag).long(a.flag).help(help::<S>(a, tree.as_ref()));
            let (arg, off) = match a.value {
                AliasValue::Switch { off: Some(off) } => {
                    let help = format!("Turns off --{} [{}]", a.flag, a.key);
                    let off_arg = Arg::new(off).long(off).action(ArgAction::SetTrue).help(help);
                    (arg.action(ArgAction::SetTrue).overrides_with(off), Some(off_arg))
                }
                AliasValue::Switch { off: None } => (arg.action(ArgAction::SetTrue), None),
                AliasValue::Name(names) => {
                    (arg.value_name(a.value_name).value_parser(PossibleValuesParser::new(names())), None)
                }
                AliasValue::Via => {
                    (arg.value_name(a.value_name).action(ArgAction::Append).allow_hyphen_values(true), None)
                }
                AliasValue::Push => (arg.value_name(a.value_name).allow_hyphen_values(true), None),
                AliasValue::Count | AliasValue::Text => (arg.value_name(a.value_name), None),
            };
            cmd = cmd.arg(a.conflicts.iter().fold(arg, |arg, c| arg.conflicts_with(*c)));
            if let Some(off) = off {
                cmd = cmd.arg(off);
            }
        }
        cmd
    }

    fn augment_args_for_update(cmd: Command) -> Command {
        Self::augment_args(cmd)
    }
}

impl<S: AliasSet> FromArgMatches for Aliases<S> {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        let mut given = Vec::new();
        let text = |v: &str| AliasInput::Text(v.to_string());
        for a in aliases::<S>() {
            match a.value {
                AliasValue::Switch { off } => {
                    if m.get_flag(a.flag) {
                        given.push((a, text("true")));
                    } else if off.is_some_and(|off| m.get_flag(off)) {
                        given.push((a, text("false")));
                    }
                }
                AliasValue::Via => {
                    given.extend(m.get_many::<String>(a.flag).into_iter().flatten().map(|v| (a, text(v))));
                }
                _ => given.extend(m.get_one::<String>(a.flag).map(|v| (a, text(v)))),
            }
        }
        Ok(Self { given, set: PhantomData })
    }

    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}
