//! Where in a scenario script something was written, for messages that point at it.

use serde::{Deserialize, Serialize};
use std::fmt;

/// A line and column in the scenario (1-based), and the library module when not the script itself.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Loc {
    pub line: usize,
    pub column: usize,
    /// The library module (e.g. `paper`) when the call was made inside one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub module: Option<String>,
}

impl fmt::Display for Loc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.module {
            Some(m) => write!(f, "line {}, column {} of module '{m}'", self.line, self.column),
            None => write!(f, "line {}, column {}", self.line, self.column),
        }
    }
}

impl Loc {
    /// `line:column`, or `module:line:column` inside a library module: the stored form.
    pub fn short(&self) -> String {
        match &self.module {
            Some(m) => format!("{m}:{}:{}", self.line, self.column),
            None => format!("{}:{}", self.line, self.column),
        }
    }
}

impl Loc {
    /// Reads [`Loc::short`] back (`14:9`, `paper:14:9`).
    pub fn parse_short(s: &str) -> Option<Self> {
        let mut parts = s.rsplitn(3, ':');
        let column = parts.next()?.parse().ok()?;
        let line = parts.next()?.parse().ok()?;
        let module = parts.next().map(str::to_string);
        Some(Self { line, column, module })
    }
}

/// Deserializes an optional place written either as a [`Loc`] object or in its short text
/// form (`"14:9"`, as stores and older reports keep it).
pub fn deserialize_loc_opt<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Loc>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Either {
        Text(String),
        Object(Loc),
    }
    Ok(match Option::<Either>::deserialize(d)? {
        None => None,
        Some(Either::Object(l)) => Some(l),
        Some(Either::Text(t)) => Loc::parse_short(&t),
    })
}

/// "line L, column C: " when the place is known, else nothing; a prefix for messages.
pub fn at_prefix(at: &Option<Loc>) -> String {
    at.as_ref().map(|l| format!("{l}: ")).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_short_form_reads_back() {
        let l = Loc { line: 14, column: 9, module: Some("paper".into()) };
        assert_eq!(Loc::parse_short(&l.short()), Some(l));
        assert_eq!(Loc::parse_short("5:1"), Some(Loc { line: 5, column: 1, module: None }));
        assert_eq!(Loc::parse_short("x"), None);
    }
}
