//! Conversions from script values (Rhai `Dynamic`) to the plan's numbers and JSON
//! values, with messages that name the argument and the type a person would say.

use rhai::{Array, Dynamic, INT, Map};
use serde_json::Value;

/// A Rhai type name as a person says it.
pub(crate) fn type_word(rhai_name: &str) -> &str {
    match rhai_name {
        "i64" | "i32" | "integer" => "integer",
        "f64" | "f32" | "float" => "float",
        "&str | ImmutableString | String" | "string" | "ImmutableString" | "&str" => "string",
        "bool" => "bool",
        "()" => "nothing",
        "array" => "array",
        "map" => "map",
        "char" => "char",
        other if other.contains("Array") => "array",
        other if other.contains("Map") => "map",
        other => other,
    }
}

/// The value's type as a person says it.
pub(crate) fn type_of(d: &Dynamic) -> &str {
    if d.is_string() { "string" } else { type_word(d.type_name()) }
}

/// A finite number from an integer or a float; `what` names the argument.
pub(crate) fn num(d: &Dynamic, what: &str) -> Result<f64, String> {
    let x = if let Ok(f) = d.as_float() {
        f
    } else if let Ok(i) = d.as_int() {
        i as f64
    } else {
        return Err(format!("{what} must be a number, got {} {}", article(type_of(d)), type_of(d)));
    };
    if x.is_finite() { Ok(x) } else { Err(format!("{what} must be a finite number, got {x}")) }
}

/// A string argument; `what` names it.
pub(crate) fn string(d: &Dynamic, what: &str) -> Result<String, String> {
    if d.is_string() {
        Ok(d.to_string())
    } else {
        Err(format!("{what} must be a string, got {} {}", article(type_of(d)), type_of(d)))
    }
}

/// An array argument (a range like `0..10` counts as one, if it has at most `max_range`
/// values: its length is checked before it is expanded); `what` names it.
pub(crate) fn array(d: &Dynamic, what: &str, max_range: usize) -> Result<Array, String> {
    let range = |shown: String, start: INT, len: i128| -> Result<Array, String> {
        let len = usize::try_from(len.max(0)).unwrap_or(usize::MAX);
        if len > max_range {
            return Err(format!(
                "{what}: the range {shown} has {len} values, more than the limit of {max_range} points"
            ));
        }
        Ok((0..len).map(|i| Dynamic::from_int(start + i as INT)).collect())
    };
    if let Some(r) = d.read_lock::<std::ops::Range<INT>>() {
        let (start, end) = (r.start, r.end);
        return range(format!("{start}..{end}"), start, i128::from(end) - i128::from(start));
    }
    if let Some(r) = d.read_lock::<std::ops::RangeInclusive<INT>>() {
        let (start, end) = (*r.start(), *r.end());
        return range(format!("{start}..={end}"), start, i128::from(end) - i128::from(start) + 1);
    }
    d.clone()
        .into_array()
        .map_err(|t| format!("{what} must be an array like [1.0, 2.0], got {}", type_word(t)))
}

/// A map argument; `what` names it.
pub(crate) fn map(d: &Dynamic, what: &str) -> Result<Map, String> {
    d.clone()
        .try_cast::<Map>()
        .ok_or_else(|| format!("{what} must be a map like #{{ name: [1.0, 2.0] }}, got {}", type_of(d)))
}

/// A JSON value from a number, bool, string, or arrays and maps of them.
pub(crate) fn to_json(d: &Dynamic, what: &str) -> Result<Value, String> {
    if let Ok(b) = d.as_bool() {
        return Ok(Value::Bool(b));
    }
    if let Ok(i) = d.as_int() {
        return Ok(Value::from(i));
    }
    if d.as_float().is_ok() {
        let x = num(d, what)?;
        return serde_json::Number::from_f64(x)
            .map(Value::Number)
            .ok_or_else(|| format!("{what} is not finite"));
    }
    if d.is_string() {
        return Ok(Value::String(d.to_string()));
    }
    if d.is_array() {
        let a = array(d, what, 0)?;
        return a.iter().map(|x| to_json(x, what)).collect::<Result<Vec<_>, _>>().map(Value::Array);
    }
    if d.is_map() {
        let m = map(d, what)?;
        let mut out = serde_json::Map::new();
        for (k, v) in &m {
            out.insert(k.to_string(), to_json(v, what)?);
        }
        return Ok(Value::Object(out));
    }
    Err(format!("{what} must be a number, bool, string, array or map, got {}", type_of(d)))
}

/// A script value from a JSON value (a parameter's value at a sweep point).
pub(crate) fn from_json(v: &Value) -> Dynamic {
    match v {
        Value::Bool(b) => Dynamic::from_bool(*b),
        Value::Number(n) => match n.as_i64() {
            Some(i) => Dynamic::from_int(i),
            None => Dynamic::from_float(n.as_f64().unwrap_or(f64::NAN)),
        },
        Value::String(s) => Dynamic::from(s.clone()),
        Value::Array(a) => Dynamic::from_array(a.iter().map(from_json).collect()),
        Value::Object(m) => {
            Dynamic::from_map(m.iter().map(|(k, v)| (k.as_str().into(), from_json(v))).collect())
        }
        Value::Null => Dynamic::UNIT,
    }
}

fn article(word: &str) -> &'static str {
    if word.starts_with(['a', 'e', 'i', 'o', 'u']) { "an" } else { "a" }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_come_from_ints_and_floats_only() {
        assert_eq!(num(&Dynamic::from(4_i64), "s"), Ok(4.0));
        assert_eq!(num(&Dynamic::from(0.5_f64), "s"), Ok(0.5));
        assert_eq!(num(&Dynamic::from("x"), "seconds"), Err("seconds must be a number, got a string".into()));
        assert!(num(&Dynamic::from(f64::NAN), "s").unwrap_err().contains("finite"));
    }

    #[test]
    fn json_values_nest() {
        let a: Array = vec![Dynamic::from(1_i64), Dynamic::from(true)];
        assert_eq!(to_json(&Dynamic::from(a), "v"), Ok(serde_json::json!([1, true])));
        assert!(to_json(&Dynamic::UNIT, "v").unwrap_err().contains("nothing"));
    }
}
