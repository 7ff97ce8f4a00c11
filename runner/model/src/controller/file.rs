//! The controller file format (docs/model.md §9, `reference-controller.json`): parsing with
//! unknown keys rejected and every matrix checked for shape before it becomes data.

use super::number::{Entry, quote_non_finite};
use super::state_space::StateSpace;
use super::{Controller, InnerForm};
use crate::error::{Result, config_err};
use nalgebra::{DMatrix, DVector, RowDVector};
use serde::Deserialize;
use serde_json::{Map, Value};

/// A controller as written in JSON.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerFile {
    name: String,
    #[serde(default)]
    description: Option<String>,
    sample_time_s: Entry,
    outer_kp: Entry,
    /// When true, `inner` is continuous-time and is discretised with Tustin.
    #[serde(default)]
    continuous: bool,
    inner: InnerFile,
    /// Figures the controller is documented to achieve (docs/model.md §10); free-form.
    #[serde(default)]
    expected: Map<String, Value>,
    /// How the controller was made (e.g. by `hssv design`); free-form.
    #[serde(default)]
    provenance: Map<String, Value>,
}

/// The inner state space as rows of numbers.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InnerFile {
    #[serde(rename = "A")]
    a: Vec<Vec<Entry>>,
    #[serde(rename = "B")]
    b: Vec<Vec<Entry>>,
    #[serde(rename = "C")]
    c: Vec<Vec<Entry>>,
    #[serde(rename = "D")]
    d: Vec<Vec<Entry>>,
}

/// Parses and validates a controller from JSON text; `origin` names it in errors.
pub(super) fn parse(text: &str, origin: &str) -> Result<Controller> {
    let err = |msg: String| config_err(format!("controller {origin}: {msg}"));
    let file: ControllerFile =
        serde_json::from_str(&quote_non_finite(text)).map_err(|e| err(e.to_string()))?;
    let inner = inner(&file.inner).map_err(err)?;
    let form = if file.continuous { InnerForm::Continuous } else { InnerForm::Discrete };
    let mut c = Controller::new(&file.name, file.sample_time_s.0, file.outer_kp.0, inner, form)
        .map_err(|e| err(e.to_string()))?;
    c.description = file.description;
    if let Some(d) = file.expected.get("delay_s") {
        match d.as_f64() {
            Some(v) if v.is_finite() && (0.0..=super::DESIGN_DELAY_MAX_S).contains(&v) => {}
            _ => {
                return Err(err(format!(
                    "expected.delay_s (the loop delay it was designed for) must be a number of seconds \
                     from 0 to {}, got {d}",
                    super::DESIGN_DELAY_MAX_S
                )));
            }
        }
    }
    c.expected = file.expected;
    c.provenance = file.provenance;
    Ok(c)
}

/// The file form of a controller: discrete `inner`, `expected` and `provenance` when present.
pub(super) fn write(c: &Controller) -> Value {
    let s = &c.inner;
    let n = s.order();
    let a: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| s.a[(i, j)]).collect()).collect();
    let mut out = serde_json::json!({
        "name": c.name,
        "sample_time_s": c.sample_time_s,
        "outer_kp": c.outer_kp,
        "inner": {
            "A": a,
            "B": s.b.iter().map(|&x| vec![x]).collect::<Vec<_>>(),
            "C": [s.c.iter().copied().collect::<Vec<_>>()],
            "D": [[s.d]],
        },
    });
    if let Some(d) = &c.description {
        out["description"] = Value::String(d.clone());
    }
    if !c.expected.is_empty() {
        out["expected"] = Value::Object(c.expected.clone());
    }
    if !c.provenance.is_empty() {
        out["provenance"] = Value::Object(c.provenance.clone());
    }
    out
}

/// Checks the shapes (A n×n, B n×1, C 1×n, D 1×1) and builds the state space.
fn inner(f: &InnerFile) -> std::result::Result<StateSpace, String> {
    let n = f.a.len();
    let a = matrix(&f.a, "A", n, n, "square, one row and one column per state")?;
    let b = matrix(&f.b, "B", n, 1, "one row per state of A, one column for the pitch-rate error input")?;
    let c = matrix(&f.c, "C", 1, n, "one row for the cavitator command, one column per state of A")?;
    let d = matrix(&f.d, "D", 1, 1, "the direct gain from pitch-rate error to cavitator command")?;
    Ok(StateSpace {
        a,
        b: DVector::from_column_slice(b.as_slice()),
        c: RowDVector::from_row_slice(c.as_slice()),
        d: d[(0, 0)],
    })
}

fn matrix(
    rows: &[Vec<Entry>],
    name: &str,
    r: usize,
    c: usize,
    why: &str,
) -> std::result::Result<DMatrix<f64>, String> {
    let shape = format!("inner.{name} must be {r}×{c} ({why})");
    if rows.len() != r {
        return Err(format!("{shape}; found {} rows", rows.len()));
    }
    if let Some((i, row)) = rows.iter().enumerate().find(|(_, row)| row.len() != c) {
        return Err(format!("{shape}; row {i} has {} entries", row.len()));
    }
    Ok(DMatrix::from_fn(r, c, |i, j| rows[i][j].0))
}
