//! Overrides by dotted name (`vehicle.fin_cl_alpha`, `backend.delay_s`, …) and their
//! generic application to any serde configuration struct through `serde_json::Value`.

use model::error::{Result, config_err};
use model::vehicle::VehicleConfig;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Map, Value};
use std::collections::BTreeMap;

/// Dotted name → value, sorted by name (so a plan prints and hashes the same every time).
pub type Overrides = BTreeMap<String, Value>;

/// The groups an override name may start with.
pub const OVERRIDE_PREFIXES: &[&str] = &["vehicle.", "controller.", "backend."];

/// Names accepted under `controller.`: the ones a run can apply (`RunSpec::from_plan`):
/// the outer gain K_θ, and `inner_gain`, a factor on the inner controller K_q(z) (nominal 1),
/// so `scale("controller.inner_gain", 1.2)` is the whole controller's gain × 1.2.
pub const CONTROLLER_KEYS: &[&str] = &["outer_kp", "inner_gain"];

/// Names accepted under `backend.`; to be replaced by the backend's `SimConfig` fields.
pub const BACKEND_KEYS: &[&str] = &[
    "delay_s",
    "step_s",
    "gust_amplitude_deg",
    "hydro_noise_n_rms",
    "hydro_noise_band_hz",
    "sensor_noise_force_n_rms",
    "sensor_noise_torque_nm_rms",
    "bias_force_n",
    "bias_torque_nm",
    "noise",
    "actuator.omega_rad_s",
    "actuator.zeta",
];

/// The factor of a relative override, `{"scale": s}`: the setting's own value times `s`
/// (how Monte Carlo's relative distributions perturb a setting whose nominal value the
/// compiler cannot know).
pub fn scale_of(v: &Value) -> Option<f64> {
    match v {
        Value::Object(m) if m.len() == 1 => m.get("scale").and_then(Value::as_f64).filter(|s| s.is_finite()),
        _ => None,
    }
}

/// A relative override's value: `{"scale": s}`.
pub fn scaled(s: f64) -> Value {
    let mut m = Map::new();
    m.insert("scale".into(), serde_json::Number::from_f64(s).map_or(Value::Null, Value::Number));
    Value::Object(m)
}

/// The overrides whose names start with `prefix`, with the prefix removed.
pub fn strip_prefix(overrides: &Overrides, prefix: &str) -> Overrides {
    overrides
        .iter()
        .filter_map(|(k, v)| k.strip_prefix(prefix).map(|rest| (rest.to_string(), v.clone())))
        .collect()
}

/// Applies the overrides under `prefix` to a copy of `value` by a round trip through
/// JSON. An unknown field (with the known ones listed) or a wrong type is an error
/// naming the override.
pub fn apply_overrides<T: Serialize + DeserializeOwned>(
    value: &T,
    prefix: &str,
    overrides: &Overrides,
) -> Result<T> {
    let base = serde_json::to_value(value)
        .map_err(|e| config_err(format!("cannot represent the {prefix}* configuration: {e}")))?;
    let mine: Vec<(&String, &Value)> = overrides.iter().filter(|(k, _)| k.starts_with(prefix)).collect();
    if mine.is_empty() {
        return from_json(base, prefix, None);
    }
    // One at a time first, so that an error names the override that caused it.
    for (name, v) in &mine {
        let mut one = base.clone();
        set_path(&mut one, name, &name[prefix.len()..], (*v).clone())?;
        let typed: T = from_json(one, prefix, Some(name))?;
        check_present(&typed, name, &name[prefix.len()..], &base)?;
    }
    let mut all = base;
    for (name, v) in &mine {
        set_path(&mut all, name, &name[prefix.len()..], (*v).clone())?;
    }
    from_json(all, prefix, None)
}

/// Checks an override name (and, for `vehicle.*`, the value's type) at scenario-compile
/// time, before the run's own configuration structs are loaded.
pub fn check_override(name: &str, value: &Value) -> std::result::Result<(), crate::PlanError> {
    if let Some(key) = name.strip_prefix("vehicle.") {
        let base = VehicleConfig::preset(crate::DEFAULT_VEHICLE)?;
        if key.is_empty() {
            return Err(crate::PlanError::NoVehicleField(name.to_string()));
        }
        if key.starts_with("envelope") {
            let none = crate::RunConfig {
                overrides: Overrides::from([(name.to_string(), value.clone())]),
                ..crate::RunConfig::default()
            };
            none.apply_vehicle(&base)?;
        }
        let one = Overrides::from([(name.to_string(), value.clone())]);
        return Ok(apply_overrides(&base, "vehicle.", &one).map(|_| ())?);
    }
    let (group, key, known) = if let Some(key) = name.strip_prefix("controller.") {
        ("controller", key, CONTROLLER_KEYS)
    } else if let Some(key) = name.strip_prefix("backend.") {
        ("backend", key, BACKEND_KEYS)
    } else {
        return Err(crate::PlanError::UnknownOverride { name: name.to_string() });
    };
    if !known.contains(&key) {
        return Err(crate::PlanError::UnknownSetting {
            group,
            name: name.to_string(),
            known: known.join(", "),
        });
    }
    let numbers = |v: &Value| matches!(v, Value::Array(a) if !a.is_empty() && a.iter().all(Value::is_number));
    match value {
        Value::Number(_) | Value::Bool(_) => Ok(()),
        v if numbers(v) || scale_of(v).is_some() => Ok(()),
        other => Err(crate::PlanError::OverrideType { name: name.to_string(), got: json_type(other) }),
    }
}

/// A JSON value's type, as a person says it.
pub(crate) fn json_type(v: &Value) -> &'static str {
    match v {
        Value::Null => "nothing",
        Value::Bool(_) => "a bool",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "a map",
    }
}

fn from_json<T: DeserializeOwned>(v: Value, prefix: &str, name: Option<&str>) -> Result<T> {
    serde_json::from_value(v).map_err(|e| match name {
        Some(n) => config_err(format!("override {n}: {e}")),
        None => config_err(format!("{prefix}* overrides: {e}")),
    })
}

/// Writes `v` at the dotted `path` inside `root`, creating missing groups.
fn set_path(root: &mut Value, name: &str, path: &str, v: Value) -> Result<()> {
    let parts: Vec<&str> = path.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(config_err(format!("override '{name}' has an empty part in its name")));
    }
    let mut here = root;
    for (i, part) in parts.iter().enumerate() {
        let map = match here {
            Value::Object(m) => m,
            other => {
                let group = parts[..i].join(".");
                return Err(config_err(format!(
                    "override '{name}': '{group}' holds {}, not a group of settings",
                    json_type(other)
                )));
            }
        };
        if i + 1 == parts.len() {
            let v = match scale_of(&v) {
                Some(s) => {
                    let base = map.get(*part).and_then(Value::as_f64).ok_or_else(|| {
                        config_err(format!("override '{name}': a relative value needs a number to scale"))
                    })?;
                    serde_json::Number::from_f64(base * s).map(Value::Number).ok_or_else(|| {
                        config_err(format!("override '{name}': {base} × {s} is not a finite number"))
                    })?
                }
                None => v,
            };
            map.insert(part.to_string(), v);
            return Ok(());
        }
        here = map.entry(part.to_string()).or_insert_with(|| Value::Object(Map::new()));
    }
    Ok(())
}

/// For structs that ignore unknown fields: the overridden path must survive the round trip.
fn check_present<T: Serialize>(typed: &T, name: &str, path: &str, base: &Value) -> Result<()> {
    let Ok(out) = serde_json::to_value(typed) else { return Ok(()) };
    let mut here = &out;
    let mut known = base;
    for part in path.split('.') {
        match here.get(part) {
            Some(next) => {
                here = next;
                known = known.get(part).unwrap_or(&Value::Null);
            }
            None => {
                let names: Vec<&str> = match known {
                    Value::Object(m) => m.keys().map(String::as_str).collect(),
                    _ => Vec::new(),
                };
                return Err(config_err(format!(
                    "unknown override '{name}': no field '{part}' (known: {})",
                    names.join(", ")
                )));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;
    use serde_json::json;

    fn preset() -> VehicleConfig {
        VehicleConfig::preset("tunnel-scale-2015").unwrap()
    }

    fn one(name: &str, v: Value) -> Overrides {
        Overrides::from([(name.to_string(), v)])
    }

    #[test]
    fn a_vehicle_field_is_replaced_and_others_ignored() {
        let mut o = one("vehicle.fin_cl_alpha", json!(3.6));
        o.insert("backend.delay_s".into(), json!(0.15));
        let v = apply_overrides(&preset(), "vehicle.", &o).unwrap();
        assert_eq!(v.fin_cl_alpha, 3.6);
        assert_eq!(v.mass, preset().mass);
    }

    #[test]
    fn an_integer_fills_a_float_field() {
        let v = apply_overrides(&preset(), "vehicle.", &one("vehicle.mass", json!(3))).unwrap();
        assert_eq!(v.mass, 3.0);
    }

    #[test]
    fn an_unknown_field_lists_the_known_ones() {
        let e = apply_overrides(&preset(), "vehicle.", &one("vehicle.masss", json!(3.0))).unwrap_err();
        let e = e.to_string();
        assert!(
            e.contains("vehicle.masss") && e.contains("unknown field") && e.contains("fin_cl_alpha"),
            "{e}"
        );
    }

    #[test]
    fn a_wrong_type_names_the_override() {
        let e = apply_overrides(&preset(), "vehicle.", &one("vehicle.mass", json!("heavy"))).unwrap_err();
        assert!(e.to_string().contains("override vehicle.mass: invalid type"), "{e}");
    }

    #[test]
    fn nested_fields_and_lenient_structs_are_checked() {
        #[derive(Debug, Serialize, Deserialize)]
        struct Inner {
            zeta: f64,
        }
        #[derive(Debug, Serialize, Deserialize)]
        struct Lenient {
            delay_s: f64,
            actuator: Inner,
        }
        let base = Lenient { delay_s: 0.1, actuator: Inner { zeta: 0.7 } };
        let v = apply_overrides(&base, "backend.", &one("backend.actuator.zeta", json!(0.5))).unwrap();
        assert_eq!(v.actuator.zeta, 0.5);
        let e = apply_overrides(&base, "backend.", &one("backend.dleay_s", json!(0.5))).unwrap_err();
        assert!(e.to_string().contains("no field 'dleay_s' (known: actuator, delay_s)"), "{e}");
        let e = apply_overrides(&base, "backend.", &one("backend.delay_s.x", json!(0.5))).unwrap_err();
        assert!(e.to_string().contains("'delay_s' holds a number"), "{e}");
    }

    #[test]
    fn check_time_names() {
        assert!(check_override("vehicle.fin_cl_alpha", &json!(3.6)).is_ok());
        assert!(check_override("controller.outer_kp", &json!(3)).is_ok());
        assert!(check_override("backend.actuator.zeta", &json!(0.5)).is_ok());
        assert!(check_override("backend.hydro_noise_band_hz", &json!([3, 15])).is_ok());
        let e = check_override("backend.dealy_s", &json!(0.1)).unwrap_err().to_string();
        assert!(e.contains("unknown backend setting 'backend.dealy_s'") && e.contains("delay_s"), "{e}");
        let e = check_override("plant.mass", &json!(1)).unwrap_err().to_string();
        assert!(e.contains("'vehicle.'"), "{e}");
        let e = check_override("controller.outer_kp", &json!("x")).unwrap_err().to_string();
        assert!(e.contains("must be a number"), "{e}");
    }
}
