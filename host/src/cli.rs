//! clap value parsers: `--case` and `--policy` become a [`GivenCase`] and a [`Heuristic`]
//! while the command line is parsed, so a handler never sees a name, and `--help` lists every
//! name the program knows.

use std::ffi::OsStr;

use clap::builder::{PossibleValue, TypedValueParser};
use clap::error::ErrorKind;
use plume_runtime::case::NamedCase;
use plume_runtime::policy::Heuristic;

use crate::case::{GivenCase, parse_case, parse_given_case};
use crate::policy::parse_heuristic;

/// `--case NAME`: a [`GivenCase`].
#[derive(Clone, Copy, Debug, Default)]
pub struct CaseParser;

/// `--case NAME` where only a named case will do (a robot's configuration): a
/// [`NamedCase`].
#[derive(Clone, Copy, Debug, Default)]
pub struct NamedCaseParser;

/// `--policy NAME`: a [`Heuristic`].
#[derive(Clone, Copy, Debug, Default)]
pub struct HeuristicParser;

fn utf8<'v>(cmd: &clap::Command, value: &'v OsStr) -> Result<&'v str, clap::Error> {
    value
        .to_str()
        .ok_or_else(|| clap::Error::new(ErrorKind::InvalidUtf8).with_cmd(cmd))
}

fn invalid(cmd: &clap::Command, arg: Option<&clap::Arg>, e: impl std::fmt::Display) -> clap::Error {
    let flag = arg.map_or_else(String::new, |a| format!("for '{a}': "));
    clap::Error::raw(
        ErrorKind::InvalidValue,
        format!("invalid value {flag}{e}\n"),
    )
    .with_cmd(cmd)
}

impl TypedValueParser for CaseParser {
    type Value = GivenCase;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &OsStr,
    ) -> Result<GivenCase, clap::Error> {
        parse_given_case(utf8(cmd, value)?).map_err(|e| invalid(cmd, arg, e))
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        Some(Box::new(
            NamedCase::ALL.iter().map(|c| PossibleValue::new(c.name())),
        ))
    }
}

impl TypedValueParser for NamedCaseParser {
    type Value = NamedCase;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &OsStr,
    ) -> Result<NamedCase, clap::Error> {
        parse_case(utf8(cmd, value)?).map_err(|e| invalid(cmd, arg, e))
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        CaseParser.possible_values()
    }
}

impl TypedValueParser for HeuristicParser {
    type Value = Heuristic;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &OsStr,
    ) -> Result<Heuristic, clap::Error> {
        parse_heuristic(utf8(cmd, value)?).map_err(|e| invalid(cmd, arg, e))
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        Some(Box::new(
            Heuristic::ALL.iter().map(|h| PossibleValue::new(h.name())),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{Arg, Command};

    fn command() -> Command {
        Command::new("t")
            .arg(Arg::new("case").long("case").value_parser(CaseParser))
            .arg(
                Arg::new("policy")
                    .long("policy")
                    .value_parser(HeuristicParser),
            )
    }

    #[test]
    fn names_become_values_and_bad_ones_are_refused_with_the_known() {
        let m = command()
            .try_get_matches_from(["t", "--case", "windy-21x11", "--policy", "greedy"])
            .unwrap();
        assert_eq!(
            m.get_one::<GivenCase>("case").unwrap().name(),
            "windy-21x11"
        );
        assert_eq!(m.get_one::<Heuristic>("policy"), Some(&Heuristic::Greedy));
        let e = command()
            .try_get_matches_from(["t", "--case", "nowhere"])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown case \"nowhere\"; known cases: isotropic-small"),
            "{e}"
        );
        let e = command()
            .try_get_matches_from(["t", "--policy", "oracle"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown policy \"oracle\""), "{e}");
    }
}
