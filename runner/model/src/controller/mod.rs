//! Controllers as data (docs/model.md §9): a cascade with an outer pitch gain and an inner
//! discrete pitch-rate state space, loaded from a preset or a JSON file.

mod cascade;
mod file;

mod number;
mod state_space;

pub use cascade::{Cascade, limit};
pub use state_space::StateSpace;

use crate::error::{Result, config_err};
use serde_json::{Map, Value, json};

/// Built-in controller presets, by name.
/// The longest design delay a controller file may record, s: the loop analysis sizes its delay
/// line from it (docs/model.md §10).
pub const DESIGN_DELAY_MAX_S: f64 = 2.0;

const PRESETS: &[(&str, &str)] = &[("reference", include_str!("../../presets/controllers/reference.json"))];

/// Whether an inner state space is given in discrete time or in continuous time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InnerForm {
    /// x[k+1] = A x[k] + B e[k] at the sample time.
    Discrete,
    /// ẋ = A x + B e, discretised with Tustin at the sample time.
    Continuous,
}

/// A validated cascade controller: q_ref = outer_kp (θ_ref − θ), δc = K_q(z)(q_ref − q).
#[derive(Clone, Debug, PartialEq)]
pub struct Controller {
    /// Name as written in the file (not part of the content hash).
    pub name: String,
    /// Free text from the file.
    pub description: Option<String>,
    /// Sample time T, s (the inner state space is discrete at this T).
    pub sample_time_s: f64,
    /// Outer proportional gain K_θ, (rad/s)/rad.
    pub outer_kp: f64,
    /// The inner controller K_q(z), discrete.
    pub inner: StateSpace,
    /// The figures the file documents (its `expected` block), free-form.
    pub expected: Map<String, Value>,
    /// How the controller was made (its `provenance` block: tool, vehicle, weights…), free-form.
    pub provenance: Map<String, Value>,
}

impl Controller {
    /// Validates the parts of a controller; a continuous inner system is discretised
    /// with Tustin at `sample_time_s`.
    pub fn new(
        name: &str,
        sample_time_s: f64,
        outer_kp: f64,
        inner: StateSpace,
        form: InnerForm,
    ) -> Result<Self> {
        if name.trim().is_empty() {
            return Err(config_err("the controller name is empty"));
        }
        if !(sample_time_s.is_finite() && sample_time_s > 0.0) {
            return Err(config_err(format!(
                "sample_time_s must be a positive finite number of seconds, got {sample_time_s}"
            )));
        }
        if !outer_kp.is_finite() {
            return Err(config_err(format!("outer_kp must be finite, got {outer_kp}")));
        }
        check_finite(&inner)?;
        let n = inner.order();
        if inner.a.ncols() != n || inner.b.len() != n || inner.c.len() != n {
            return Err(config_err(format!(
                "inner state space has inconsistent shapes: A {}×{}, B {}×1, C 1×{} (expected A n×n, B n×1, C 1×n)",
                inner.a.nrows(),
                inner.a.ncols(),
                inner.b.len(),
                inner.c.len()
            )));
        }
        let inner = match form {
            InnerForm::Discrete => inner,
            InnerForm::Continuous => inner.tustin(sample_time_s)?,
        };
        Ok(Self {
            name: name.to_string(),
            description: None,
            sample_time_s,
            outer_kp,
            inner,
            expected: Map::new(),
            provenance: Map::new(),
        })
    }

    /// Parses a controller from JSON text in the format of `reference-controller.json`.
    pub fn from_json(text: &str, origin: &str) -> Result<Self> {
        file::parse(text, origin)
    }

    /// The controller in its JSON file format (discrete inner state space), which
    /// [`Controller::from_json`] reads back to the same dynamics.
    pub fn to_json(&self) -> Value {
        file::write(self)
    }

    /// The names of the built-in presets.
    pub fn preset_names() -> impl Iterator<Item = &'static str> {
        PRESETS.iter().map(|(n, _)| *n)
    }

    /// A built-in preset by name.
    pub fn preset(name: &str) -> Result<Self> {
        let (_, text) = PRESETS.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            let known: Vec<_> = Self::preset_names().collect();
            config_err(format!(
                "unknown controller preset '{name}' (known: {}; or give a path to a .json file)",
                known.join(", ")
            ))
        })?;
        Self::from_json(text, name)
    }

    /// A preset name, or else a path to a JSON file.
    pub fn load(name_or_path: &str) -> Result<Self> {
        let path = std::path::Path::new(name_or_path);
        let looks_like_path = name_or_path.ends_with(".json") || name_or_path.contains('/');
        if !looks_like_path && !path.exists() {
            return Self::preset(name_or_path);
        }
        let text = std::fs::read_to_string(path)
            .map_err(|source| crate::Error::Io { path: name_or_path.to_string(), source })?;
        Self::from_json(&text, name_or_path)
    }

    /// A documented figure from the `expected` block, if it is a number.
    pub fn expected_figure(&self, key: &str) -> Option<f64> {
        self.expected.get(key).and_then(Value::as_f64)
    }

    /// The loop delay the controller was designed for, s, when its file records one: an
    /// `expected.delay_s` figure, else the `hssv design` weights' `delay_s` in its provenance
    /// (docs/model.md §9); one outside 0 to [`DESIGN_DELAY_MAX_S`] is none.
    pub fn design_delay_s(&self) -> Option<f64> {
        let from_weights = || self.provenance.get("weights")?.get("delay_s")?.as_f64();
        self.expected_figure("delay_s")
            .or_else(from_weights)
            .filter(|d| d.is_finite() && (0.0..=DESIGN_DELAY_MAX_S).contains(d))
    }

    /// "fnv1a64:<16 hex digits>" over a canonical JSON form of the dynamics (sample
    /// time, outer gain, discrete A, B, C, D); the name and description do not count.
    pub fn content_hash(&self) -> String {
        let z = |x: f64| x + 0.0; // −0 and +0 behave the same
        let s = &self.inner;
        let rows: Vec<Vec<f64>> =
            (0..s.order()).map(|i| (0..s.order()).map(|j| z(s.a[(i, j)])).collect()).collect();
        let canonical = json!({
            "sample_time_s": z(self.sample_time_s),
            "outer_kp": z(self.outer_kp),
            "A": rows,
            "B": s.b.iter().map(|&x| z(x)).collect::<Vec<_>>(),
            "C": s.c.iter().map(|&x| z(x)).collect::<Vec<_>>(),
            "D": z(s.d),
        });
        format!("fnv1a64:{:016x}", crate::hash::fnv1a64(canonical.to_string().as_bytes()))
    }

    /// A fresh runtime instance of this controller, state zero.
    pub fn cascade(&self) -> Cascade {
        Cascade::new(self)
    }
}

/// Rejects NaN and ±∞ entries, naming the first one found.
fn check_finite(s: &StateSpace) -> Result<()> {
    let bad = |what: String, v: f64| Err(config_err(format!("{what} is {v}; every entry must be finite")));
    for i in 0..s.a.nrows() {
        for j in 0..s.a.ncols() {
            if !s.a[(i, j)].is_finite() {
                return bad(format!("inner.A[{i}][{j}]"), s.a[(i, j)]);
            }
        }
    }
    if let Some(i) = s.b.iter().position(|x| !x.is_finite()) {
        return bad(format!("inner.B[{i}][0]"), s.b[i]);
    }
    if let Some(j) = s.c.iter().position(|x| !x.is_finite()) {
        return bad(format!("inner.C[0][{j}]"), s.c[j]);
    }
    if !s.d.is_finite() {
        return bad("inner.D[0][0]".into(), s.d);
    }
    Ok(())
}

#[cfg(test)]
mod tests;
