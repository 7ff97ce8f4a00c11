//! The envelope every run is judged by besides the script's own checks (docs/model.md §12):
//! pitch and pitch rate, cavitator saturation, steps that go the wrong way and steps that never
//! get there. The defaults come from the vehicle file and, on a rig run, the rig's limits where
//! tighter; a script may tighten any limit, and relaxing one past its default needs a reason.

use crate::Loc;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The envelope's limits, in the units their names say (degrees at the surface).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Envelope {
    /// Largest |θ − θ0|, deg.
    pub pitch_deg: f64,
    /// Largest |q|, deg/s.
    pub pitch_rate_deg_s: f64,
    /// Largest share of the run with the cavitator at its limit (closed loop).
    pub saturation_fraction: f64,
    /// Largest move of θ beyond a step's old level, away from its new one, % of the step (closed loop).
    pub wrong_way_pct: f64,
    /// Largest steady-state error of a step, % of the step: a step that never gets to its
    /// level (closed loop).
    pub step_error_pct: f64,
}

impl Default for Envelope {
    /// Wide enough for every scenario of the library (the largest pitch reference a plan may
    /// ask is 15°, `[limits] theta_ref_max_deg`), narrow enough that a departure fails.
    fn default() -> Self {
        Self {
            pitch_deg: 30.0,
            pitch_rate_deg_s: 120.0,
            saturation_fraction: 0.25,
            wrong_way_pct: 100.0,
            step_error_pct: 50.0,
        }
    }
}

/// Where a check's bound came from (an envelope limit's default, or the script that wrote it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnvelopeSource {
    /// [`Envelope::default`]: the vehicle file states no such limit.
    BuiltIn,
    /// The vehicle file's `[envelope]`.
    Vehicle,
    /// The rig's `[rig.limits]`, tighter than the vehicle's (a rig run).
    Rig,
    /// The script: its `envelope(#{ … })`, or a check it wrote itself.
    Script,
}

impl EnvelopeSource {
    /// Every source, as stored: `built_in`, `vehicle`, `rig`, `script`.
    pub const ALL: [Self; 4] = [Self::BuiltIn, Self::Vehicle, Self::Rig, Self::Script];

    /// The stored name.
    pub fn name(self) -> &'static str {
        match self {
            Self::BuiltIn => "built_in",
            Self::Vehicle => "vehicle",
            Self::Rig => "rig",
            Self::Script => "script",
        }
    }

    /// The source stored as `name`.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// How a check's message names it.
    pub fn describe(self) -> &'static str {
        match self {
            Self::BuiltIn => "the built-in default",
            Self::Vehicle => "the vehicle file",
            Self::Rig => "the rig limits",
            Self::Script => "the script",
        }
    }
}

/// The envelope limits a rig states (`[rig.limits] max_pitch_deg`, `max_pitch_rate_deg_s`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RigEnvelope {
    pub pitch_deg: Option<f64>,
    pub pitch_rate_deg_s: Option<f64>,
}

/// A run's envelope before the script changes it, and where each limit came from: the vehicle
/// file's `[envelope]`, tightened by the rig's limits on a rig run, else the built-in default
/// (docs/model.md §12). What a script relaxes is measured against these.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvelopeDefaults {
    pub envelope: Envelope,
    /// One per limit, in the order of [`ENVELOPE_LIMITS`].
    sources: [EnvelopeSource; 5],
}

impl Default for EnvelopeDefaults {
    fn default() -> Self {
        Self { envelope: Envelope::default(), sources: [EnvelopeSource::BuiltIn; 5] }
    }
}

impl EnvelopeDefaults {
    /// The defaults of a run on a vehicle whose file states `vehicle` and, for a rig run, a rig
    /// stating `rig`: the rig's limit wins where it is tighter.
    pub fn derive(vehicle: Option<&model::vehicle::EnvelopeConfig>, rig: Option<&RigEnvelope>) -> Self {
        let mut d = Self::default();
        if let Some(v) = vehicle {
            d.set("pitch_deg", v.max_pitch_deg, EnvelopeSource::Vehicle, false);
            d.set("pitch_rate_deg_s", v.max_pitch_rate_dps, EnvelopeSource::Vehicle, false);
            d.set("saturation_fraction", v.max_saturation_fraction, EnvelopeSource::Vehicle, false);
        }
        if let Some(r) = rig {
            d.set("pitch_deg", r.pitch_deg, EnvelopeSource::Rig, true);
            d.set("pitch_rate_deg_s", r.pitch_rate_deg_s, EnvelopeSource::Rig, true);
        }
        d
    }

    fn set(&mut self, name: &str, value: Option<f64>, from: EnvelopeSource, only_tighter: bool) {
        let (Some(v), Some(i)) = (value, ENVELOPE_LIMITS.iter().position(|l| l.name == name)) else { return };
        let Some(slot) = self.envelope.slot(name) else { return };
        if !only_tighter || v < *slot {
            *slot = v;
            self.sources[i] = from;
        }
    }

    /// Where the limit `name` came from.
    pub fn source(&self, name: &str) -> Option<EnvelopeSource> {
        ENVELOPE_LIMITS.iter().position(|l| l.name == name).map(|i| self.sources[i])
    }
}

/// One limit of the envelope: its name (a script's key), unit, whether it applies to an
/// open-loop plan, and what it bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EnvelopeLimit {
    pub name: &'static str,
    pub unit: &'static str,
    pub open_loop: bool,
    pub description: &'static str,
}

impl EnvelopeLimit {
    /// Whether it is measured per pitch step (and applies only to a plan with one).
    pub fn per_step(&self) -> bool {
        matches!(self.name, "wrong_way_pct" | "step_error_pct")
    }
}

/// Every limit, in the order the checks are listed.
pub const ENVELOPE_LIMITS: &[EnvelopeLimit] = &[
    EnvelopeLimit { name: "pitch_deg", unit: "deg", open_loop: true, description: "largest |θ − θ0|" },
    EnvelopeLimit { name: "pitch_rate_deg_s", unit: "deg/s", open_loop: true, description: "largest |q|" },
    EnvelopeLimit {
        name: "saturation_fraction",
        unit: "1",
        open_loop: false,
        description: "share of the run with the cavitator at its limit",
    },
    EnvelopeLimit {
        name: "wrong_way_pct",
        unit: "%",
        open_loop: false,
        description: "largest move of θ beyond a step's old level, away from its new one, in % of the step",
    },
    EnvelopeLimit {
        name: "step_error_pct",
        unit: "%",
        open_loop: false,
        description: "largest steady-state error of a step, in % of the step",
    },
];

/// What a script changed of the default envelope (`envelope(#{ … })`), and why.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvelopeChange {
    /// Limit name → its new value, in the limit's unit.
    pub limits: BTreeMap<String, f64>,
    /// Why a limit is wider than its default (required then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<Loc>,
}

/// A change the envelope refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvelopeError {
    #[error("the envelope has no limit '{0}' (known: {list})", list = names())]
    Unknown(String),
    #[error("the envelope's {name} must be a finite number > 0, got {value}")]
    NotPositive { name: String, value: f64 },
    #[error(
        "the envelope's {name} of {value} is wider than its default of {default} ({}): give the reason, like envelope(#{{ {name}: {value}, reason: \"why\" }})",
        from.describe()
    )]
    NoReason { name: String, value: f64, default: f64, from: EnvelopeSource },
}

fn names() -> String {
    ENVELOPE_LIMITS.iter().map(|l| l.name).collect::<Vec<_>>().join(", ")
}

impl Envelope {
    /// The value of the limit `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        Some(match name {
            "pitch_deg" => self.pitch_deg,
            "pitch_rate_deg_s" => self.pitch_rate_deg_s,
            "saturation_fraction" => self.saturation_fraction,
            "wrong_way_pct" => self.wrong_way_pct,
            "step_error_pct" => self.step_error_pct,
            _ => return None,
        })
    }

    fn slot(&mut self, name: &str) -> Option<&mut f64> {
        Some(match name {
            "pitch_deg" => &mut self.pitch_deg,
            "pitch_rate_deg_s" => &mut self.pitch_rate_deg_s,
            "saturation_fraction" => &mut self.saturation_fraction,
            "wrong_way_pct" => &mut self.wrong_way_pct,
            "step_error_pct" => &mut self.step_error_pct,
            _ => return None,
        })
    }

    /// Whether `change` names only known limits with finite positive values (what it relaxes is
    /// judged once the vehicle is known: [`Envelope::with_defaults`]).
    pub fn validate(change: &EnvelopeChange) -> Result<(), EnvelopeError> {
        let unbounded = EnvelopeDefaults {
            envelope: Self {
                pitch_deg: f64::INFINITY,
                pitch_rate_deg_s: f64::INFINITY,
                saturation_fraction: f64::INFINITY,
                wrong_way_pct: f64::INFINITY,
                step_error_pct: f64::INFINITY,
            },
            ..EnvelopeDefaults::default()
        };
        Self::with_defaults(&unbounded, Some(change)).map(|_| ())
    }

    /// The built-in default envelope with `change` applied: see [`Envelope::with_defaults`].
    pub fn with(change: Option<&EnvelopeChange>) -> Result<Self, EnvelopeError> {
        Self::with_defaults(&EnvelopeDefaults::default(), change)
    }

    /// `defaults` with `change` applied: every name known, every value finite and positive,
    /// and a reason for any limit wider than its default.
    pub fn with_defaults(
        defaults: &EnvelopeDefaults,
        change: Option<&EnvelopeChange>,
    ) -> Result<Self, EnvelopeError> {
        let default = defaults.envelope;
        let mut env = default;
        let Some(change) = change else { return Ok(env) };
        let reason = change.reason.as_deref().is_some_and(|r| !r.trim().is_empty());
        for (name, &value) in &change.limits {
            let dflt = default.get(name).ok_or_else(|| EnvelopeError::Unknown(name.clone()))?;
            if !(value.is_finite() && value > 0.0) {
                return Err(EnvelopeError::NotPositive { name: name.clone(), value });
            }
            if value > dflt && !reason {
                let from = defaults.source(name).unwrap_or(EnvelopeSource::BuiltIn);
                return Err(EnvelopeError::NoReason { name: name.clone(), value, default: dflt, from });
            }
            if let Some(slot) = env.slot(name) {
                *slot = value;
            }
        }
        Ok(env)
    }

    /// The limits wider than the built-in defaults, as `name value (default d)`.
    pub fn relaxed(&self) -> Vec<String> {
        let d = Self::default();
        ENVELOPE_LIMITS
            .iter()
            .filter_map(|l| {
                let (v, dv) = (self.get(l.name)?, d.get(l.name)?);
                (v > dv).then(|| {
                    format!("{} {} (default {})", l.name, crate::bound_text(v), crate::bound_text(dv))
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn change(pairs: &[(&str, f64)], reason: Option<&str>) -> EnvelopeChange {
        EnvelopeChange {
            limits: pairs.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            reason: reason.map(str::to_string),
            at: None,
        }
    }

    #[test]
    fn tightening_needs_no_reason_and_relaxing_does() {
        let e = Envelope::with(Some(&change(&[("pitch_deg", 10.0)], None))).unwrap();
        assert_eq!(e.pitch_deg, 10.0);
        assert!(e.relaxed().is_empty());
        let err = Envelope::with(Some(&change(&[("saturation_fraction", 0.5)], None))).unwrap_err();
        assert!(
            err.to_string().contains(
                "saturation_fraction of 0.5 is wider than its default of 0.25 (the built-in default)"
            ),
            "{err}"
        );
        let blank = Envelope::with(Some(&change(&[("saturation_fraction", 0.5)], Some("  "))));
        assert!(matches!(blank, Err(EnvelopeError::NoReason { .. })));
        let e =
            Envelope::with(Some(&change(&[("saturation_fraction", 0.5)], Some("bang-bang test")))).unwrap();
        assert_eq!(e.relaxed(), vec!["saturation_fraction 0.5 (default 0.25)".to_string()]);
    }

    #[test]
    fn unknown_names_and_bad_values_are_refused_by_name() {
        let err = Envelope::with(Some(&change(&[("pitch", 10.0)], None))).unwrap_err();
        assert!(err.to_string().contains("no limit 'pitch' (known: pitch_deg,"), "{err}");
        for v in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let err = Envelope::with(Some(&change(&[("pitch_deg", v)], Some("r")))).unwrap_err();
            assert!(matches!(&err, EnvelopeError::NotPositive { name, .. } if name == "pitch_deg"), "{err}");
        }
    }

    #[test]
    fn the_vehicle_file_sets_the_defaults_and_a_tighter_rig_limit_wins() {
        let vehicle = model::vehicle::EnvelopeConfig {
            max_pitch_deg: Some(12.0),
            max_pitch_rate_dps: Some(60.0),
            max_saturation_fraction: None,
        };
        let d = EnvelopeDefaults::derive(Some(&vehicle), None);
        assert_eq!((d.envelope.pitch_deg, d.source("pitch_deg")), (12.0, Some(EnvelopeSource::Vehicle)));
        let sat = (d.envelope.saturation_fraction, d.source("saturation_fraction"));
        assert_eq!(sat, (0.25, Some(EnvelopeSource::BuiltIn)));
        // The rig is tighter on pitch, looser on pitch rate: only the tighter one wins.
        let rig = RigEnvelope { pitch_deg: Some(8.0), pitch_rate_deg_s: Some(90.0) };
        let d = EnvelopeDefaults::derive(Some(&vehicle), Some(&rig));
        assert_eq!((d.envelope.pitch_deg, d.source("pitch_deg")), (8.0, Some(EnvelopeSource::Rig)));
        let rate = (d.envelope.pitch_rate_deg_s, d.source("pitch_rate_deg_s"));
        assert_eq!(rate, (60.0, Some(EnvelopeSource::Vehicle)));
        // Relaxing is measured against these defaults: 10° is wider than the rig's 8°.
        let err = Envelope::with_defaults(&d, Some(&change(&[("pitch_deg", 10.0)], None))).unwrap_err();
        assert!(err.to_string().contains("wider than its default of 8 (the rig limits)"), "{err}");
        let e = Envelope::with_defaults(&d, Some(&change(&[("pitch_deg", 6.0)], None))).unwrap();
        assert_eq!(e.pitch_deg, 6.0);
    }
}
