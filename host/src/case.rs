//! Cases as command lines and configuration files give them: a name resolved once, at the
//! program's edge, into a [`GivenCase`] that configurations carry.

use plume_runtime::case::{Case, NamedCase, Preset};
use plume_runtime::model::ModelError;

/// A case name that names no case.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown case {name:?}; known cases: {}", known_case_names().join(", "))]
pub struct UnknownCase {
    /// The name given.
    pub name: String,
}

/// The named case called `name`; usable as a clap value parser.
pub fn parse_case(name: &str) -> Result<NamedCase, UnknownCase> {
    NamedCase::from_name(name).ok_or_else(|| UnknownCase {
        name: name.to_owned(),
    })
}

/// A case as a run was given it, with the name its reports use: a [`NamedCase`], or a case
/// read from a file (a policy file's own case), named after the file.
#[derive(Clone, Debug, PartialEq)]
pub struct GivenCase {
    name: String,
    named: Option<NamedCase>,
    case: Case,
}

impl GivenCase {
    /// The case `named`.
    pub fn named(named: NamedCase) -> GivenCase {
        GivenCase {
            name: named.name().to_owned(),
            named: Some(named),
            case: named.case(),
        }
    }

    /// A case that has no name of its own, called `name` in reports.
    pub fn unnamed(name: String, case: Case) -> GivenCase {
        GivenCase {
            name,
            named: None,
            case,
        }
    }

    /// The name reports use.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The named case, if it is one.
    pub fn named_case(&self) -> Option<NamedCase> {
        self.named
    }

    /// The paper's case, if it is one (it picks the paper's hyperparameters).
    pub fn preset(&self) -> Option<Preset> {
        match self.named {
            Some(NamedCase::Paper(preset)) => Some(preset),
            _ => None,
        }
    }

    /// The case.
    pub fn case(&self) -> &Case {
        &self.case
    }

    /// The same case under the name, with the step budget `t_max`. It is no longer the named
    /// case itself (it has no [`Self::named_case`]).
    pub fn with_t_max(&self, t_max: u32) -> Result<GivenCase, ModelError> {
        Ok(GivenCase {
            name: self.name.clone(),
            named: None,
            case: self.case.with_t_max(t_max)?,
        })
    }
}

impl std::fmt::Display for GivenCase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name)
    }
}

impl From<NamedCase> for GivenCase {
    fn from(named: NamedCase) -> Self {
        GivenCase::named(named)
    }
}

impl From<Preset> for GivenCase {
    fn from(preset: Preset) -> Self {
        GivenCase::named(NamedCase::Paper(preset))
    }
}

/// The case called `name`, as a [`GivenCase`]; usable as a clap value parser.
pub fn parse_given_case(name: &str) -> Result<GivenCase, UnknownCase> {
    parse_case(name).map(GivenCase::named)
}

/// Every case name, in [`NamedCase::ALL`]'s order.
pub fn known_case_names() -> Vec<&'static str> {
    NamedCase::ALL.iter().map(|c| c.name()).collect()
}

/// A case in one line, for error messages.
pub fn describe_case(case: &Case) -> String {
    format!(
        "{}x{} grid, start {}, {:?}, {} hit values",
        case.grid().nx(),
        case.grid().ny(),
        case.start(),
        case.hit_model(),
        case.hit_values()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_resolve_and_unknown_ones_list_the_known() {
        assert_eq!(
            parse_case("windy-21x11").unwrap().case(),
            NamedCase::Windy21x11.case()
        );
        let message = parse_case("windy").unwrap_err().to_string();
        assert!(message.starts_with("unknown case \"windy\"; known cases: isotropic-small,"));
        assert!(message.ends_with("windy-21x11"));
        let given = parse_given_case("windy-detections").unwrap();
        assert_eq!(given.name(), "windy-detections");
        assert_eq!(given.preset(), Some(Preset::WindyDetections));
        assert_eq!(parse_given_case("isotropic-7x7").unwrap().preset(), None);
    }
}
