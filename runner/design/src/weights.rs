//! The weights file (TOML) of a mixed-sensitivity design: first-order weights on S, KS
//! and T, the Padé order of the delay, the controller's sample time and outer gain.

use crate::error::{DesignError, Result};
use crate::lti::Lti;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// A first-order weight (s/M + ω)/(s + ω A) on S (and on KS when not a constant).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SensitivityWeight {
    /// M: the high-frequency bound on |S| is M (the weight tends to 1/M).
    #[schema(exclusive_minimum = 0.0)]
    pub m: f64,
    /// ω: the desired bandwidth, rad/s.
    #[schema(exclusive_minimum = 0.0)]
    pub omega_rad_s: f64,
    /// A: the low-frequency bound on |S| (0 puts an integrator in the weight).
    #[schema(minimum = 0.0)]
    pub a: f64,
}

/// The weight on KS: a constant, or the first-order form of W1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum EffortWeight {
    /// W2(s) = gain.
    Constant(ConstantWeight),
    /// W2(s) = (s/M + ω)/(s + ω A).
    Shaped(SensitivityWeight),
}

/// A constant weight.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ConstantWeight {
    /// The gain.
    #[schema(exclusive_minimum = 0.0)]
    pub gain: f64,
}

/// A first-order weight (s + ω/M)/(A s + ω) on T.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ComplementaryWeight {
    /// M: the low-frequency bound on |T|.
    #[schema(exclusive_minimum = 0.0)]
    pub m: f64,
    /// ω: the frequency above which |T| must roll off, rad/s.
    #[schema(exclusive_minimum = 0.0)]
    pub omega_rad_s: f64,
    /// A: the high-frequency bound on |T| (> 0: the weight must be proper).
    #[schema(exclusive_minimum = 0.0)]
    pub a: f64,
}

/// Everything a design needs besides the vehicle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Weights {
    /// Name of the controller written (default "hinf-<vehicle>").
    #[serde(default)]
    pub name: Option<String>,
    /// Controller sample time, s; the continuous controller is discretised with Tustin at it.
    #[schema(exclusive_minimum = 0.0)]
    pub sample_time_s: f64,
    /// Outer proportional pitch gain K_θ, (rad/s)/rad.
    pub outer_kp: f64,
    /// Order n of the (n, n) Padé approximant of the loop delay in the design plant (0: no delay).
    #[schema(maximum = 10)]
    pub pade_order: usize,
    /// The loop delay the Padé approximant stands for, s (default 0.1, the paper's).
    #[serde(default = "default_delay")]
    #[schema(minimum = 0.0)]
    pub delay_s: f64,
    /// Relative width of the final γ bracket (default 1e-4).
    #[serde(default = "default_tolerance")]
    #[schema(exclusive_minimum = 0.0, maximum = 0.01)]
    pub gamma_tolerance: f64,
    /// The controller is the central one at this multiple of the optimal γ (default 1.1, in
    /// [1, 10]): at γ_opt itself the central controller has poles far beyond the sample rate
    /// and loses the loop once it is sampled.
    #[serde(default = "default_factor")]
    #[schema(minimum = 1.0, maximum = 10.0)]
    pub controller_gamma_factor: f64,
    /// Weight on S.
    #[serde(default)]
    pub w1: Option<SensitivityWeight>,
    /// Weight on KS.
    #[serde(default)]
    pub w2: Option<EffortWeight>,
    /// Weight on T.
    #[serde(default)]
    pub w3: Option<ComplementaryWeight>,
}

fn default_delay() -> f64 {
    0.1
}
fn default_tolerance() -> f64 {
    1e-4
}
fn default_factor() -> f64 {
    1.1
}

/// Highest Padé order accepted (beyond it the approximant's realisation is ill-conditioned).
pub const MAX_PADE_ORDER: usize = 10;

impl Weights {
    /// Parses and validates a weights file; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let w: Weights = toml::from_str(text)
            .map_err(|e| DesignError::Weights { origin: origin.to_string(), message: e.to_string() })?;
        w.validate(origin)?;
        Ok(w)
    }

    /// Reads a weights file.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| DesignError::Io { path: path.display().to_string(), source })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Checks every value, naming the field.
    pub fn validate(&self, origin: &str) -> Result<()> {
        let bad = |field: &str, why: &str, v: f64| {
            Err(DesignError::Weights {
                origin: origin.to_string(),
                message: format!("{field} {why}, got {v}"),
            })
        };
        let pos = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { bad(field, "must be a finite number > 0", v) }
        };
        let nonneg = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 { Ok(()) } else { bad(field, "must be a finite number >= 0", v) }
        };
        pos("sample_time_s", self.sample_time_s)?;
        if !self.outer_kp.is_finite() {
            return bad("outer_kp", "must be finite", self.outer_kp);
        }
        if self.pade_order > MAX_PADE_ORDER {
            return bad("pade_order", &format!("must be at most {MAX_PADE_ORDER}"), self.pade_order as f64);
        }
        nonneg("delay_s", self.delay_s)?;
        if !(self.gamma_tolerance > 0.0 && self.gamma_tolerance <= 0.01) {
            return bad("gamma_tolerance", "must lie in (0, 0.01]", self.gamma_tolerance);
        }
        if !(self.controller_gamma_factor >= 1.0 && self.controller_gamma_factor <= 10.0) {
            return bad("controller_gamma_factor", "must lie in [1, 10]", self.controller_gamma_factor);
        }
        let shaped = |prefix: &str, w: &SensitivityWeight| -> Result<()> {
            pos(&format!("{prefix}.m"), w.m)?;
            pos(&format!("{prefix}.omega_rad_s"), w.omega_rad_s)?;
            nonneg(&format!("{prefix}.a"), w.a)
        };
        if let Some(w) = &self.w1 {
            shaped("w1", w)?;
        }
        match &self.w2 {
            Some(EffortWeight::Constant(c)) => pos("w2.gain", c.gain)?,
            Some(EffortWeight::Shaped(w)) => shaped("w2", w)?,
            None => {}
        }
        if let Some(w) = &self.w3 {
            pos("w3.m", w.m)?;
            pos("w3.omega_rad_s", w.omega_rad_s)?;
            pos("w3.a", w.a)?;
        }
        if self.w1.is_none() && self.w2.is_none() && self.w3.is_none() {
            return Err(DesignError::Weights {
                origin: origin.to_string(),
                message: "give at least one of [w1], [w2], [w3]".into(),
            });
        }
        Ok(())
    }
}

impl SensitivityWeight {
    /// (s/M + ω)/(s + ω A).
    pub fn lti(&self) -> Lti {
        Lti::first_order(1.0 / self.m, self.omega_rad_s, 1.0, self.omega_rad_s * self.a)
    }
}

impl EffortWeight {
    /// The constant or the first-order form.
    pub fn lti(&self) -> Lti {
        match self {
            EffortWeight::Constant(c) => Lti::gain(DMatrix::from_element(1, 1, c.gain)),
            EffortWeight::Shaped(w) => w.lti(),
        }
    }
}

impl ComplementaryWeight {
    /// (s + ω/M)/(A s + ω).
    pub fn lti(&self) -> Lti {
        Lti::first_order(1.0, self.omega_rad_s / self.m, self.a, self.omega_rad_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::REFERENCE_WEIGHTS as REFERENCE;
    use nalgebra::Complex;

    #[test]
    fn parses_the_reference_weights_and_realises_them() {
        let w = Weights::from_toml(REFERENCE, "ref").unwrap();
        let s = Complex::new(0.0, 1.3);
        let w1 = w.w1.unwrap().lti().at(s)[(0, 0)];
        let want = (s / 2.5 + 4.6) / (s + 0.046);
        assert!((w1 - want).norm() < 1e-12, "{w1} vs {want}");
        let w3 = w.w3.unwrap().lti().at(s)[(0, 0)];
        let want = (s + 2.0) / (s * 0.02 + 4.0);
        assert!((w3 - want).norm() < 1e-12, "{w3} vs {want}");
        assert_eq!(w.w2, Some(EffortWeight::Constant(ConstantWeight { gain: 0.02 })));
        assert_eq!(w.delay_s, 0.1);
    }

    #[test]
    fn names_the_bad_field() {
        for (change, want) in [
            (("a = 0.02", "a = 0.0"), "w3.a must be a finite number > 0, got 0"),
            (("gain = 0.02", "gain = -1"), "w2.gain must be a finite number > 0, got -1"),
            (("pade_order = 4", "pade_order = 40"), "pade_order must be at most 10"),
            (("sample_time_s = 0.025", "sample_time_s = 0"), "sample_time_s must be a finite number > 0"),
            (("m = 2.5", "mm = 2.5"), "unknown field"),
        ] {
            let text = REFERENCE.replacen(change.0, change.1, 1);
            let e = Weights::from_toml(&text, "w.toml").unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
            assert!(e.starts_with("weights w.toml"), "{e}");
        }
    }
}
