//! `--help` lists what the code accepts: every enum-valued flag's values come from its enum
//! (`ControllerKind::ALL`, `Case::ALL`, the `ValueEnum`s), the help shows them, and every value
//! the help lists parses.

use clap::CommandFactory as _;
use cli::app::Cli;
use controllers::ControllerKind;
use reference::Case;

/// A command line that reaches `cmd` (by `path`) with `--flag value`, its required positionals
/// and subcommand filled in.
fn argv(path: &[String], cmd: &clap::Command, flag: &str, value: &str) -> Vec<String> {
    let mut v = vec!["spoolbench".to_owned()];
    v.extend(path.iter().cloned());
    v.push(format!("--{flag}"));
    v.push(value.to_owned());
    let fill = |c: &clap::Command, v: &mut Vec<String>| {
        for a in c.get_positionals().filter(|a| a.is_required_set()) {
            v.push(format!("{}-x", a.get_id()));
        }
        // the other required options, with the first value each lists
        for a in c.get_opts().filter(|a| a.is_required_set()) {
            let Some(long) = a.get_long().filter(|l| *l != flag) else {
                continue;
            };
            let first = a
                .get_possible_values()
                .first()
                .map(|p| p.get_name().to_owned());
            v.push(format!("--{long}"));
            v.push(first.unwrap_or_else(|| "x".to_owned()));
        }
    };
    fill(cmd, &mut v);
    if let Some(sub) = cmd.get_subcommands().next() {
        v.push(sub.get_name().to_owned());
        fill(sub, &mut v);
    }
    v
}

/// Every (subcommand path, flag, listed values) of the CLI.
fn valued_flags() -> Vec<(Vec<String>, clap::Command, String, Vec<String>)> {
    let mut out = Vec::new();
    let mut stack = vec![(Vec::<String>::new(), Cli::command())];
    while let Some((path, mut cmd)) = stack.pop() {
        cmd.build();
        for a in cmd.get_arguments() {
            let values: Vec<String> = a
                .get_possible_values()
                .iter()
                .filter(|p| !p.is_hide_set())
                .map(|p| p.get_name().to_owned())
                .collect();
            if let (Some(long), false) = (a.get_long(), values.is_empty()) {
                out.push((path.clone(), cmd.clone(), long.to_owned(), values));
            }
        }
        for sub in cmd.get_subcommands() {
            let mut p = path.clone();
            p.push(sub.get_name().to_owned());
            stack.push((p, sub.clone()));
        }
    }
    out
}

#[test]
fn every_value_a_help_lists_parses() {
    let flags = valued_flags();
    assert!(
        flags.len() >= 6,
        "{:?}",
        flags.iter().map(|f| &f.2).collect::<Vec<_>>()
    );
    for (path, cmd, flag, values) in &flags {
        let mut c = cmd.clone();
        let help = c.render_help().to_string();
        for v in values {
            assert!(
                help.contains(v.as_str()),
                "spoolbench {} --help does not list {v} for --{flag}:\n{help}",
                path.join(" ")
            );
            let args = argv(path, cmd, flag, v);
            if let Err(e) = Cli::try_parse_from_args(&args) {
                panic!("{args:?}: the help lists {v}, but it does not parse: {e}");
            }
        }
    }
}

#[test]
fn controller_and_case_flags_list_exactly_the_enums() {
    let names: Vec<String> = ControllerKind::ALL
        .iter()
        .map(|k| k.name().to_owned())
        .collect();
    let cases: Vec<String> = Case::ALL.iter().map(|c| c.number().to_string()).collect();
    let mut seen = 0;
    for (path, _, flag, values) in valued_flags() {
        let listed: Vec<String> = values.into_iter().filter(|v| v != "all").collect();
        match flag.as_str() {
            "controller" => assert_eq!(listed, names, "spoolbench {} --controller", path.join(" ")),
            "case" => assert_eq!(listed, cases, "spoolbench {} --case", path.join(" ")),
            _ => continue,
        }
        seen += 1;
    }
    // sim and run each have both
    assert!(seen >= 4, "{seen} controller/case flags found");
    // names are matched without regard to case, as ControllerKind::from_str does
    let lower = ["spoolbench", "run", "--controller", "c1-qs"];
    assert!(Cli::try_parse_from_args(&lower).is_ok());
}

trait ParseArgs {
    fn try_parse_from_args<S: AsRef<str>>(args: &[S]) -> Result<Cli, clap::Error>;
}

impl ParseArgs for Cli {
    fn try_parse_from_args<S: AsRef<str>>(args: &[S]) -> Result<Cli, clap::Error> {
        <Cli as clap::Parser>::try_parse_from(args.iter().map(AsRef::as_ref))
    }
}
