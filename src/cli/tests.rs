//! The help texts: every argument of every subcommand has one, and the defaults they show
//! are the embedded config's (so that neither can go stale).

use super::Cli;
use crate::config::Config;
use clap::CommandFactory;

/// `(command path, argument id, help)` of every argument of `cmd` and its subcommands,
/// without clap's own `--help` and `--version`.
fn arguments(cmd: &clap::Command, path: &str, out: &mut Vec<(String, String, String)>) {
    let path = if path.is_empty() { cmd.get_name().to_string() } else { format!("{path} {}", cmd.get_name()) };
    for arg in cmd.get_arguments() {
        let id = arg.get_id().as_str();
        if id == "help" || id == "version" {
            continue;
        }
        let help = arg.get_help().or(arg.get_long_help()).map(|h| h.to_string()).unwrap_or_default();
        out.push((path.clone(), id.to_string(), help));
    }
    for sub in cmd.get_subcommands() {
        arguments(sub, &path, out);
    }
}

fn all() -> Vec<(String, String, String)> {
    let mut out = Vec::new();
    arguments(&Cli::command(), "", &mut out);
    out
}

/// The help of `--id` of `command` (e.g. `"promp-rollout fit"`).
fn help_of(command: &str, id: &str) -> String {
    let all = all();
    let found = all.iter().find(|(c, i, _)| c == command && i == id);
    found.unwrap_or_else(|| panic!("{command} has no argument {id}")).2.clone()
}

#[test]
fn every_argument_of_every_subcommand_has_a_help_text() {
    let all = all();
    // The walk must reach the subcommands' own arguments, not only the global ones.
    assert!(all.iter().any(|(c, i, _)| c == "promp-rollout bench" && i == "backend"), "{all:?}");
    let missing: Vec<String> =
        all.iter().filter(|(_, _, h)| h.trim().is_empty()).map(|(c, i, _)| format!("{c} --{i}")).collect();
    assert!(missing.is_empty(), "arguments without a help text: {missing:?}");
}

#[test]
fn shown_defaults_are_the_embedded_configs() {
    let c = Config::embedded();
    let on = |b: bool| if b { "on" } else { "off" }.to_string();
    let run = "promp-rollout batch-eval";
    for (command, id, value) in [
        (run, "rollouts", c.rollouts.n.to_string()),
        (run, "demos", c.demos.n.to_string()),
        (run, "seed", c.seed.to_string()),
        (run, "out", c.output.dir.clone()),
        (run, "pd", on(c.control.pd)),
        (run, "clip", on(c.control.clip)),
        (run, "model", c.model.kind.name().to_string()),
        (run, "law", c.control.law.name().to_string()),
        ("promp-rollout bench", "seed", c.seed.to_string()),
        ("promp-rollout bench", "system", crate::bench::BENCH_SYSTEM.name().to_string()),
        ("promp-rollout demos", "system", c.system.kind.name().to_string()),
        ("promp-rollout fit", "basis", c.promp.basis.to_string()),
        ("promp-rollout fit", "width", c.promp.width.to_string()),
        ("promp-rollout fit", "ridge", format!("{:e}", c.promp.ridge)),
        ("promp-rollout fit", "obs_noise", format!("{:e}", c.promp.obs_noise)),
    ] {
        let help = help_of(command, id);
        assert!(help.contains(&format!("[default: {value}]")), "{command} --{id}: {help:?} should show {value}");
    }
    // Flags without a default show none (not an empty or made-up one).
    for id in ["demos-file", "promp", "via", "push", "no-pd"] {
        let help = help_of(run, id);
        assert!(!help.contains("default:"), "--{id}: {help:?}");
    }
}

#[test]
fn help_texts_carry_no_rustdoc_markup() {
    for (c, i, h) in all() {
        assert!(!h.contains("[`") && !h.contains("`]"), "{c} --{i} shows rustdoc markup: {h:?}");
    }
}
