//! Whole numbers as JSON Schema has them: `3` and `3.0` are both the integer 3, so the
//! request bodies' integer fields accept an integral float as well (and nothing else).

use serde::de::{self, Deserializer, Visitor};

struct Int;

impl Visitor<'_> for Int {
    type Value = i64;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("an integer")
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<i64, E> {
        Ok(v)
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<i64, E> {
        i64::try_from(v).map_err(|_| E::custom(format!("{v} is too large")))
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<i64, E> {
        // 2^63 is the first float past i64::MAX.
        if v.fract() == 0.0 && v.abs() < 9_223_372_036_854_775_808.0 {
            Ok(v as i64)
        } else {
            Err(E::invalid_type(de::Unexpected::Float(v), &self))
        }
    }
}

/// An integer (or an integral float).
pub fn de<'de, D: Deserializer<'de>>(d: D) -> Result<i64, D::Error> {
    d.deserialize_any(Int)
}

/// An optional integer (or an integral float); `null` is none.
pub fn de_opt<'de, D: Deserializer<'de>>(d: D) -> Result<Option<i64>, D::Error> {
    struct Opt;
    impl<'de> Visitor<'de> for Opt {
        type Value = Option<i64>;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("an integer or null")
        }
        fn visit_none<E: de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_unit<E: de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
            de(d).map(Some)
        }
    }
    d.deserialize_option(Opt)
}

/// A whole number in `0..=u32::MAX` (or such an integral float).
pub fn de_u32<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    let v = de(d)?;
    u32::try_from(v).map_err(|_| de::Error::custom(format!("{v} is outside 0..={}", u32::MAX)))
}

/// A whole number ≥ 0 (or such an integral float).
pub fn de_u64<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    let v = de(d)?;
    u64::try_from(v).map_err(|_| de::Error::custom(format!("{v} is negative")))
}

#[cfg(test)]
mod tests {
    #[derive(serde::Deserialize)]
    struct T {
        #[serde(deserialize_with = "super::de")]
        n: i64,
        #[serde(default, deserialize_with = "super::de_opt")]
        m: Option<i64>,
    }

    #[test]
    fn integral_floats_are_integers_and_nothing_else_is() {
        let t: T = serde_json::from_str(r#"{"n": 3.0, "m": 7}"#).unwrap();
        assert_eq!((t.n, t.m), (3, Some(7)));
        let t: T = serde_json::from_str(r#"{"n": -2, "m": null}"#).unwrap();
        assert_eq!((t.n, t.m), (-2, None));
        assert!(serde_json::from_str::<T>(r#"{"n": 2.5}"#).is_err());
        assert!(serde_json::from_str::<T>(r#"{"n": "2"}"#).is_err());
        assert!(serde_json::from_str::<T>(r#"{"n": 1e300}"#).is_err());
    }
}
