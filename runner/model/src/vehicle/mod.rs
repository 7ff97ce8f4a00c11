//! Vehicle parameters (docs/model.md §2, §6): a serde configuration with the units in the
//! field names, built-in presets, and validation into the radians-inside [`Vehicle`].

mod forces;

pub use forces::{Loads, State, SurfaceLoads, Surfaces};

use crate::actuator::ActuatorConfig;
use crate::error::{Result, config_err};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Built-in vehicle presets, by name.
const PRESETS: &[(&str, &str)] =
    &[("tunnel-scale-2015", include_str!("../../presets/vehicles/tunnel-scale-2015.toml"))];

/// Polynomial fits of the cavitator coefficients measured on a rig (docs/model.md §3):
/// C_X(δc) = a0 + a2 δc², C_Z(δc) = a1 δc + a3 δc³, as force / (½ρV²A_c), δc in rad.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CavitatorFit {
    pub a0: f64,
    pub a1: f64,
    pub a2: f64,
    #[serde(default)]
    pub a3: f64,
}

/// A vehicle as written in a TOML file: docs/model.md §2 and §6, SI units, angles in degrees
/// where the name says `_deg`. Every field but the optional ones is required.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    pub name: String,
    /// Water density, kg/m³.
    pub rho: f64,
    /// Mass, kg.
    pub mass: f64,
    /// Pitch moment of inertia about the c.g., kg m².
    pub iyy: f64,
    /// Gravitational acceleration, m/s².
    pub g: f64,
    /// Distance c.g. → cavitator centre of pressure, forward, m.
    pub x_cav: f64,
    /// Cavitator disk radius, m.
    pub cav_radius: f64,
    /// Cavitator drag coefficient at zero cavitation number.
    pub cx0: f64,
    /// Cavitation number σ.
    pub sigma: f64,
    /// Distance c.g. → fin centre of pressure, aft, m.
    pub x_fin: f64,
    /// Fin span, m (reference area A_f = span · chord).
    pub fin_span: f64,
    /// Fin chord, m.
    pub fin_chord: f64,
    /// Lift slope of both fins on A_f, 1/rad.
    pub fin_cl_alpha: f64,
    /// Drag coefficient of both fins on A_f per α², 1/rad².
    pub fin_cd_alpha2: f64,
    /// Tunnel (trim) speed V, m/s.
    pub speed: f64,
    /// Trim pitch angle θ0, degrees.
    pub theta0_deg: f64,
    /// Cavitator deflection limit (±), degrees.
    pub cav_limit_deg: f64,
    /// Fin deflection limit (±), degrees.
    pub fin_limit_deg: f64,
    /// Deflection rate limit of both surfaces (±), rad/s.
    pub rate_limit_rad_s: f64,
    /// Transducer centre → cavitator c.p., forward, m (docs/model.md §6).
    pub l_cav: f64,
    /// Transducer centre → fin c.p., forward, m (docs/model.md §6).
    pub l_fin: f64,
    /// Transducer counts per newton.
    pub counts_per_force: f64,
    /// Transducer counts per newton-metre.
    pub counts_per_torque: f64,
    /// Signed rotation from sensor axes to body axes: body = sensor_axes · sensor.
    pub sensor_axes: [[f64; 3]; 3],
    /// Cavitator deflection held in `supported` trim, degrees (default 0).
    #[serde(default)]
    pub trim_cav_deg: f64,
    /// Fin deflection held in `supported` trim, degrees (default 0).
    #[serde(default)]
    pub trim_fin_deg: f64,
    /// Measured cavitator coefficient fits; when absent the cos/sin model of docs/model.md §3 is used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cav_fit: Option<CavitatorFit>,
    /// Identified servo dynamics of the surfaces (docs/model.md §8); when absent the simulated
    /// transducer's default (or `backend.actuator.*`) is used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator: Option<ActuatorConfig>,
    /// Measured gust flow-angle amplitude at the fins, degrees (docs/model.md §8); when absent the
    /// simulated transducer's default `gust_amplitude_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gust_amplitude_deg: Option<f64>,
    /// What this vehicle may do in a run, the defaults of the built-in envelope checks
    /// (docs/model.md §12); a limit left out keeps the built-in default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub envelope: Option<EnvelopeConfig>,
}

/// The vehicle's envelope as written in its file (`[envelope]`), degrees at the surface.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvelopeConfig {
    /// Largest |θ − θ0| in a run, degrees (at most 180).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_pitch_deg: Option<f64>,
    /// Largest |q| in a run, deg/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_pitch_rate_dps: Option<f64>,
    /// Largest share of a closed-loop run with the cavitator at its limit (at most 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_saturation_fraction: Option<f64>,
}

impl EnvelopeConfig {
    /// Every limit given is finite, positive and inside its range; the error names the field.
    pub fn validate(&self, vehicle: &str) -> Result<()> {
        let limits = [
            ("max_pitch_deg", self.max_pitch_deg, 180.0),
            ("max_pitch_rate_dps", self.max_pitch_rate_dps, 1e5),
            ("max_saturation_fraction", self.max_saturation_fraction, 1.0),
        ];
        for (name, v, max) in limits {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0 && v <= max)
            {
                return Err(config_err(format!(
                    "vehicle {vehicle}: envelope.{name} must be a finite number in (0, {max}], got {v}"
                )));
            }
        }
        Ok(())
    }
}

/// The sane range of each physical value (inclusive, SI units as in the field names): far
/// beyond any tunnel or sea vehicle, yet small enough that the model's products (½ρV²A,
/// the linear model, its matrix exponential) never overflow. A value outside is refused
/// with its range named.
pub const RANGES: &[(&str, f64, f64, &str)] = &[
    ("rho", 1.0, 3000.0, "kg/m³"),
    ("mass", 1e-3, 1e5, "kg"),
    ("iyy", 1e-7, 1e5, "kg m²"),
    ("g", 0.0, 100.0, "m/s²"),
    ("x_cav", 1e-3, 100.0, "m"),
    ("cav_radius", 1e-4, 10.0, "m"),
    ("cx0", 1e-3, 10.0, ""),
    ("sigma", 0.0, 10.0, ""),
    ("x_fin", 1e-3, 100.0, "m"),
    ("fin_span", 1e-4, 10.0, "m"),
    ("fin_chord", 1e-4, 10.0, "m"),
    ("fin_cl_alpha", 1e-3, 100.0, "1/rad"),
    ("fin_cd_alpha2", 0.0, 100.0, "1/rad²"),
    ("speed", 0.01, 300.0, "m/s"),
    ("rate_limit_rad_s", 1e-3, 1e4, "rad/s"),
    ("l_cav", -100.0, 100.0, "m"),
    ("l_fin", -100.0, 100.0, "m"),
    ("counts_per_force", 1e-6, 1e9, "counts/N"),
    ("counts_per_torque", 1e-6, 1e9, "counts/(N m)"),
];

/// Largest |coefficient| of a cavitator fit (`cav_fit.a0` … `a3`).
pub const CAV_FIT_MAX: f64 = 1e3;

/// A validated vehicle: the configuration plus the derived quantities in radians
/// and SI units that the physics uses.
#[derive(Clone, Debug)]
pub struct Vehicle {
    pub config: VehicleConfig,
    /// Cavitator disk area A_c = π r², m².
    pub area_cav: f64,
    /// Fin reference area A_f = span · chord, m².
    pub area_fin: f64,
    /// C_x = cx0 (1 + σ).
    pub cx: f64,
    /// θ0, rad.
    pub theta0: f64,
    /// Cavitator limit, rad.
    pub cav_limit: f64,
    /// Fin limit, rad.
    pub fin_limit: f64,
    /// Supported-trim deflections, rad.
    pub trim_surfaces: Surfaces,
    /// Sensor → body rotation.
    pub sensor_to_body: Matrix3<f64>,
}

impl VehicleConfig {
    /// Parses a vehicle from TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| config_err(format!("vehicle {origin}: {}", e.message())))
    }

    /// The names of the built-in presets.
    pub fn preset_names() -> impl Iterator<Item = &'static str> {
        PRESETS.iter().map(|(n, _)| *n)
    }

    /// A built-in preset by name.
    pub fn preset(name: &str) -> Result<Self> {
        let (_, text) = PRESETS.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            let known: Vec<_> = Self::preset_names().collect();
            config_err(format!("unknown vehicle preset '{name}' (known: {})", known.join(", ")))
        })?;
        Self::from_toml(text, name)
    }

    /// A preset name, or else a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self> {
        let path = std::path::Path::new(name_or_path);
        let looks_like_path = name_or_path.ends_with(".toml") || name_or_path.contains('/');
        if !looks_like_path && !path.exists() {
            return Self::preset(name_or_path);
        }
        let text = std::fs::read_to_string(path)
            .map_err(|source| crate::Error::Io { path: name_or_path.to_string(), source })?;
        Self::from_toml(&text, name_or_path)
    }

    /// Validates every value and derives the physics quantities (docs/model.md §2, §6).
    pub fn build(&self) -> Result<Vehicle> {
        let c = self;
        let finite = [
            ("rho", c.rho),
            ("mass", c.mass),
            ("iyy", c.iyy),
            ("g", c.g),
            ("x_cav", c.x_cav),
            ("cav_radius", c.cav_radius),
            ("cx0", c.cx0),
            ("sigma", c.sigma),
            ("x_fin", c.x_fin),
            ("fin_span", c.fin_span),
            ("fin_chord", c.fin_chord),
            ("fin_cl_alpha", c.fin_cl_alpha),
            ("fin_cd_alpha2", c.fin_cd_alpha2),
            ("speed", c.speed),
            ("theta0_deg", c.theta0_deg),
            ("cav_limit_deg", c.cav_limit_deg),
            ("fin_limit_deg", c.fin_limit_deg),
            ("rate_limit_rad_s", c.rate_limit_rad_s),
            ("l_cav", c.l_cav),
            ("l_fin", c.l_fin),
            ("counts_per_force", c.counts_per_force),
            ("counts_per_torque", c.counts_per_torque),
            ("trim_cav_deg", c.trim_cav_deg),
            ("trim_fin_deg", c.trim_fin_deg),
        ];
        for (name, v) in finite {
            if !v.is_finite() {
                return Err(config_err(format!(
                    "vehicle {}: {name} must be a finite number, got {v}",
                    c.name
                )));
            }
        }
        let positive = [
            ("rho", c.rho),
            ("mass", c.mass),
            ("iyy", c.iyy),
            ("x_cav", c.x_cav),
            ("cav_radius", c.cav_radius),
            ("cx0", c.cx0),
            ("x_fin", c.x_fin),
            ("fin_span", c.fin_span),
            ("fin_chord", c.fin_chord),
            ("fin_cl_alpha", c.fin_cl_alpha),
            ("speed", c.speed),
            ("cav_limit_deg", c.cav_limit_deg),
            ("fin_limit_deg", c.fin_limit_deg),
            ("rate_limit_rad_s", c.rate_limit_rad_s),
            ("counts_per_force", c.counts_per_force),
            ("counts_per_torque", c.counts_per_torque),
        ];
        for (name, v) in positive {
            if v <= 0.0 {
                return Err(config_err(format!("vehicle {}: {name} must be > 0, got {v}", c.name)));
            }
        }
        for (name, v) in [("g", c.g), ("sigma", c.sigma), ("fin_cd_alpha2", c.fin_cd_alpha2)] {
            if v < 0.0 {
                return Err(config_err(format!("vehicle {}: {name} must be >= 0, got {v}", c.name)));
            }
        }
        let outside: Vec<String> = RANGES
            .iter()
            .filter_map(|&(name, lo, hi, unit)| {
                let v = finite.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)?;
                let unit = if unit.is_empty() { String::new() } else { format!(" {unit}") };
                (!(lo..=hi).contains(&v))
                    .then(|| format!("{name} = {} is outside {lo}..={hi}{unit}", crate::numeric::short(v)))
            })
            .collect();
        if !outside.is_empty() {
            return Err(config_err(format!(
                "vehicle {}: {} (the model's valid ranges)",
                c.name,
                outside.join("; ")
            )));
        }
        // The Logvinovich cavitator model holds for |α_c| < 45° (docs/model.md §3).
        for (name, v) in [("cav_limit_deg", c.cav_limit_deg), ("fin_limit_deg", c.fin_limit_deg)] {
            if v >= 45.0 {
                return Err(config_err(format!(
                    "vehicle {}: {name} must be below 45 degrees (the model's range), got {v}",
                    c.name
                )));
            }
        }
        if c.theta0_deg.abs() >= 90.0 {
            return Err(config_err(format!(
                "vehicle {}: theta0_deg must be within ±90 degrees, got {}",
                c.name, c.theta0_deg
            )));
        }
        if (c.l_cav - c.l_fin).abs() < 1e-6 {
            return Err(config_err(format!(
                "vehicle {}: l_cav ({}) and l_fin ({}) must differ, or the forces cannot be separated",
                c.name, c.l_cav, c.l_fin
            )));
        }
        for (name, v, lim) in [
            ("trim_cav_deg", c.trim_cav_deg, c.cav_limit_deg),
            ("trim_fin_deg", c.trim_fin_deg, c.fin_limit_deg),
        ] {
            if v.abs() > lim {
                return Err(config_err(format!(
                    "vehicle {}: {name} = {v} is beyond the ±{lim} degree limit",
                    c.name
                )));
            }
        }
        if let Some(fit) = c.cav_fit {
            for (name, v) in [("a0", fit.a0), ("a1", fit.a1), ("a2", fit.a2), ("a3", fit.a3)] {
                if !v.is_finite() {
                    return Err(config_err(format!("vehicle {}: cav_fit.{name} must be finite", c.name)));
                }
                if v.abs() > CAV_FIT_MAX {
                    return Err(config_err(format!(
                        "vehicle {}: cav_fit.{name} = {v} is outside -{CAV_FIT_MAX}..={CAV_FIT_MAX}",
                        c.name
                    )));
                }
            }
            if fit.a1 == 0.0 {
                return Err(config_err(format!(
                    "vehicle {}: cav_fit.a1 must be non-zero (the cavitator would produce no lift)",
                    c.name
                )));
            }
        }
        if let Some(a) = &c.actuator {
            a.validate().map_err(|e| config_err(format!("vehicle {}: {e}", c.name)))?;
        }
        if let Some(a) = c.gust_amplitude_deg
            && !(a.is_finite() && a >= 0.0)
        {
            return Err(config_err(format!(
                "vehicle {}: gust_amplitude_deg must be a finite number >= 0, got {a}",
                c.name
            )));
        }
        if let Some(e) = &c.envelope {
            e.validate(&c.name)?;
        }
        let r = Matrix3::from_fn(|i, j| c.sensor_axes[i][j]);
        if r.iter().any(|v| !v.is_finite()) || (r * r.transpose() - Matrix3::identity()).amax() > 1e-9 {
            return Err(config_err(format!(
                "vehicle {}: sensor_axes must be an orthonormal (signed rotation) matrix",
                c.name
            )));
        }
        let det = r.determinant();
        if det < 0.0 {
            return Err(config_err(format!(
                "vehicle {}: sensor_axes has determinant {det:.3}: a reflection, not a rotation \
                 (flip the sign of one row to make it +1)",
                c.name
            )));
        }
        let deg = PI / 180.0;
        Ok(Vehicle {
            config: c.clone(),
            area_cav: PI * c.cav_radius * c.cav_radius,
            area_fin: c.fin_span * c.fin_chord,
            cx: c.cx0 * (1.0 + c.sigma),
            theta0: c.theta0_deg * deg,
            cav_limit: c.cav_limit_deg * deg,
            fin_limit: c.fin_limit_deg * deg,
            trim_surfaces: Surfaces { cav: c.trim_cav_deg * deg, fin: c.trim_fin_deg * deg },
            sensor_to_body: r,
        })
    }
}

impl Vehicle {
    /// Loads and validates a preset name or a TOML file path.
    pub fn load(name_or_path: &str) -> Result<Self> {
        VehicleConfig::load(name_or_path)?.build()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn preset_text() -> String {
        PRESETS[0].1.to_string()
    }

    fn err_of(text: &str) -> String {
        match VehicleConfig::from_toml(text, "test").and_then(|c| c.build()) {
            Ok(_) => panic!("expected an error"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn preset_builds_with_the_spec_areas() {
        let v = Vehicle::load("tunnel-scale-2015").unwrap();
        assert!((v.area_cav - 1.2566e-3).abs() < 1e-7);
        assert!((v.area_fin - 7.0e-4).abs() < 1e-15);
        assert!((v.cx - 0.902).abs() < 1e-12);
        assert!((v.cav_limit - 10f64.to_radians()).abs() < 1e-15);
    }

    #[test]
    fn unknown_preset_lists_the_known_ones() {
        let e = Vehicle::load("tunnel-scale-2099").unwrap_err().to_string();
        assert!(
            e.contains("unknown vehicle preset 'tunnel-scale-2099'") && e.contains("tunnel-scale-2015"),
            "{e}"
        );
    }

    #[test]
    fn missing_and_unknown_fields_are_named() {
        let missing = preset_text().replace("mass = 2.0", "");
        assert!(err_of(&missing).contains("missing field `mass`"), "{}", err_of(&missing));
        let unknown = format!("{}\nmasss = 2.0\n", preset_text());
        assert!(err_of(&unknown).contains("unknown field `masss`"), "{}", err_of(&unknown));
    }

    #[test]
    fn non_physical_values_are_refused() {
        let cases = [
            ("mass = 2.0", "mass = 0.0", "mass must be > 0"),
            ("mass = 2.0", "mass = -1.0", "mass must be > 0"),
            ("iyy = 0.0077", "iyy = nan", "iyy must be a finite number"),
            ("speed = 4.39", "speed = inf", "speed must be a finite number"),
            ("l_fin = 0.0307", "l_fin = 0.2", "must differ"),
            ("cav_limit_deg = 10.0", "cav_limit_deg = 0.0", "cav_limit_deg must be > 0"),
            ("fin_limit_deg = 10.0", "fin_limit_deg = -5.0", "fin_limit_deg must be > 0"),
            ("fin_limit_deg = 10.0", "fin_limit_deg = 50.0", "below 45 degrees"),
            ("sigma = 0.10", "sigma = -0.1", "sigma must be >= 0"),
            (
                "cav_radius = 0.020",
                "cav_radius = 1.8446744073709552e19",
                "cav_radius = 1.8446744073709552e19 is outside 0.0001..=10 m",
            ),
            ("speed = 4.39", "speed = 1e160", "speed = 1e160 is outside 0.01..=300 m/s"),
            ("rho = 1000.0", "rho = 1e300", "rho = 1e300 is outside 1..=3000 kg/m³"),
            ("[0.0, 0.0, 1.0]]", "[0.0, 0.0, -1.0]]", "determinant -1.000: a reflection"),
            ("[0.0, 0.0, 1.0]]", "[0.0, 0.0, 2.0]]", "orthonormal"),
        ];
        for (from, to, want) in cases {
            let text = preset_text().replace(from, to);
            assert_ne!(text, preset_text(), "case {to} did not apply");
            let e = err_of(&text);
            assert!(e.contains(want), "{to}: {e}");
        }
    }

    #[test]
    fn config_round_trips_through_toml() {
        let c = VehicleConfig::preset("tunnel-scale-2015").unwrap();
        let text = toml::to_string(&c).unwrap();
        assert_eq!(VehicleConfig::from_toml(&text, "rt").unwrap(), c);
    }
}
