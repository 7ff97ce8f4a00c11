//! Matrix entries as a controller file may write them (docs/model.md §9): JSON numbers, plus the
//! `NaN` / `Infinity` literals that design tools such as Python's `json` emit, so that a
//! non-finite entry is reported by its place in the matrix instead of as a parse error.

use serde::Deserialize;
use serde::de::{self, Deserializer, Visitor};
use std::borrow::Cow;
use std::fmt;

/// One number of a controller file; may hold NaN or ±∞ until validation rejects it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Entry(pub f64);

impl<'de> Deserialize<'de> for Entry {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Entry;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Entry, E> {
                Ok(Entry(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Entry, E> {
                Ok(Entry(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Entry, E> {
                Ok(Entry(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Entry, E> {
                match v {
                    "NaN" => Ok(Entry(f64::NAN)),
                    "Infinity" => Ok(Entry(f64::INFINITY)),
                    "-Infinity" => Ok(Entry(f64::NEG_INFINITY)),
                    _ => Err(E::invalid_type(de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

const LITERALS: [&str; 3] = ["-Infinity", "Infinity", "NaN"];

/// Quotes bare `NaN`, `Infinity` and `-Infinity` tokens outside strings so that strict
/// JSON parsing reaches the validation that names the offending entry.
pub fn quote_non_finite(text: &str) -> Cow<'_, str> {
    if !LITERALS.iter().any(|l| text.contains(l)) {
        return Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len() + 16);
    let (mut in_string, mut escaped) = (false, false);
    let mut rest = text;
    while let Some(ch) = rest.chars().next() {
        if in_string {
            if escaped {
                escaped = false;
            } else if ch == '\\' {
                escaped = true;
            } else if ch == '"' {
                in_string = false;
            }
        } else if ch == '"' {
            in_string = true;
        } else if let Some(lit) = LITERALS.iter().find(|l| rest.starts_with(**l)) {
            out.push('"');
            out.push_str(lit);
            out.push('"');
            rest = &rest[lit.len()..];
            continue;
        }
        out.push(ch);
        rest = &rest[ch.len_utf8()..];
    }
    Cow::Owned(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bare_literals_are_quoted_but_strings_are_left_alone() {
        let t = r#"{"a": [NaN, -Infinity, 1], "s": "NaN \" Infinity"}"#;
        let q = quote_non_finite(t);
        assert_eq!(q, r#"{"a": ["NaN", "-Infinity", 1], "s": "NaN \" Infinity"}"#);
        let v: Vec<Entry> = serde_json::from_str(r#"["NaN", "Infinity", 2, -3.5]"#).unwrap();
        assert!(v[0].0.is_nan() && v[1].0 == f64::INFINITY && v[2].0 == 2.0 && v[3].0 == -3.5);
        assert!(serde_json::from_str::<Entry>(r#""x""#).is_err());
    }
}
