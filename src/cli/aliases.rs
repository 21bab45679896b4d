//! The commands' ergonomic flags, generated from [`crate::config::ALIASES`]: a command
//! flattens [`Aliases<S>`] with the set `S` of flags it takes.

use crate::config::{ALIASES, Alias, AliasInput, AliasValue};
use clap::builder::PossibleValuesParser;
use clap::{Arg, ArgAction, ArgMatches, Command, FromArgMatches};
use std::marker::PhantomData;

/// Which flags of the table a command takes.
pub trait AliasSet {
    /// The flags, by [`Alias::flag`]; `None`: every alias of the table.
    const FLAGS: Option<&'static [&'static str]>;
}

/// `batch-eval`: every alias (a new row of the table is a new flag of `batch-eval`).
pub struct RunFlags;
impl AliasSet for RunFlags {
    const FLAGS: Option<&'static [&'static str]> = None;
}

/// `demos` and `bench`: the system and the seed.
pub struct SystemSeedFlags;
impl AliasSet for SystemSeedFlags {
    const FLAGS: Option<&'static [&'static str]> = Some(&["system", "seed"]);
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

fn help(a: &Alias) -> String {
    format!("{} [{}]", a.help, a.key)
}

impl<S: AliasSet> clap::Args for Aliases<S> {
    fn augment_args(mut cmd: Command) -> Command {
        for a in aliases::<S>() {
            let arg = Arg::new(a.flag).long(a.flag).help(help(a));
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
