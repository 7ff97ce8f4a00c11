//! Model identification from characterisation runs (docs/model.md §3, §8; paper §III-D, §III-E,
//! §V-A): least-squares force-coefficient fits with standard errors, the servo's ARX
//! model, the gust amplitude at the fins, and a vehicle file carrying the fitted values.

mod coeffs;
mod data;
mod error;
mod gust;
mod lsq;
mod report;
mod servo;
mod vehicle_file;

pub use coeffs::{Binned, CavitatorId, Estimate, FinId};
pub use data::{Point, RunData};
pub use error::{Error, Result};
pub use gust::{GustId, GustPart};
pub use lsq::{Fit, fit, fit_in_time, fit_percent};
pub use report::render as render_report;
pub use servo::ServoId;
pub use vehicle_file::fitted_vehicle;

use model::vehicle::VehicleConfig;
use serde::Serialize;
use std::path::PathBuf;

/// Choices of the identification; the defaults suit the characterisation scenarios.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// ARX orders: poles (na ≥ 2) and input coefficients (nb ≥ 1).
    pub arx_na: usize,
    pub arx_nb: usize,
    /// The input delay is searched from 0 to this, s.
    pub max_delay_s: f64,
    /// Fraction of each run's end held out of the servo estimate to validate it.
    pub holdout: f64,
    /// Fewest deflected samples a fit accepts.
    pub min_points: usize,
    /// A sweep must reach at least ± this, degrees.
    pub min_range_deg: f64,
    /// Bin width of the per-deflection mean ± std, degrees.
    pub bin_deg: f64,
    /// Fit the cubic a3 δc³ of C_Z.
    pub cav_cubic: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            arx_na: 2,
            arx_nb: 3,
            max_delay_s: 0.3,
            holdout: 0.3,
            min_points: 200,
            min_range_deg: 3.0,
            bin_deg: 1.0,
            cav_cubic: true,
        }
    }
}

impl Options {
    /// Checks the choices, naming the one that is wrong.
    pub fn validate(&self) -> Result<()> {
        if !(self.holdout > 0.0 && self.holdout < 0.9) {
            return Err(model::Error::Config(format!(
                "the held-out fraction must be in (0, 0.9), got {}",
                self.holdout
            ))
            .into());
        }
        for (name, v) in [("max_delay_s", self.max_delay_s), ("min_range_deg", self.min_range_deg)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(
                    model::Error::Config(format!("{name} must be a finite number >= 0, got {v}")).into()
                );
            }
        }
        if !(self.bin_deg.is_finite() && self.bin_deg > 0.0) {
            return Err(model::Error::Config(format!("bin_deg must be > 0, got {}", self.bin_deg)).into());
        }
        Ok(())
    }
}

/// One run read for the identification.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunSummary {
    pub path: String,
    pub scenario: String,
    pub backend: String,
    pub samples: usize,
    pub speed_m_s: f64,
    /// Forces are absolute (the run carried the no-flow zero).
    pub absolute: bool,
}

/// Everything identified, and what was kept from the base vehicle.
#[derive(Clone, Debug, Serialize)]
pub struct Identification {
    pub runs: Vec<RunSummary>,
    pub cavitator: Option<CavitatorId>,
    pub fin: Option<FinId>,
    pub servo: Option<ServoId>,
    pub gust: Option<GustId>,
    /// What could not be identified and why (each also a comment in the vehicle file).
    pub notes: Vec<String>,
    /// The vehicle whose geometry normalised the forces and whose values are kept.
    #[serde(skip)]
    pub base: VehicleConfig,
    /// Where the base came from.
    pub base_source: String,
}

/// Identifies from the recordings (files, or folders of `.mcap`), normalising with `base`
/// (a preset or TOML file; default: the vehicle the first run flew).
pub fn identify(inputs: &[PathBuf], base: Option<&str>, opts: &Options) -> Result<Identification> {
    opts.validate()?;
    let files = data::recordings(inputs)?;
    let mut recs = Vec::with_capacity(files.len());
    for f in &files {
        recs.push(record::read(f)?);
    }
    let (base, base_source) = match base {
        Some(b) => (VehicleConfig::load(b)?, b.to_string()),
        None => {
            (data::flown_vehicle(&recs[0], &files[0])?, format!("the vehicle {} flew", files[0].display()))
        }
    };
    let vehicle = base.build()?;
    let mut runs = Vec::with_capacity(files.len());
    for (f, rec) in files.iter().zip(&recs) {
        runs.push(data::load(f, rec, &base)?);
    }
    let mut notes = Vec::new();
    let cavitator = if coeffs::cavitator_moved(&runs) {
        let c = coeffs::cavitator(&runs, vehicle.area_cav, opts)?;
        if c.a0.is_none() {
            notes.push(
                "cav_fit.a0 kept from the base vehicle: the runs carry no no-flow zero, so the axial force \
                 is known only up to a constant"
                    .into(),
            );
        }
        Some(c)
    } else {
        notes.push(
            "no cavitator sweep in the runs: the cavitator coefficients are kept from the base vehicle"
                .into(),
        );
        None
    };
    let fin = if coeffs::fin_moved(&runs) {
        Some(coeffs::fin(&runs, vehicle.area_fin, opts)?)
    } else {
        notes.push(
            "no fin sweep in the runs: fin_cl_alpha and fin_cd_alpha2 are kept from the base vehicle".into(),
        );
        None
    };
    let servo = if cavitator.is_some() {
        Some(servo::servo(&runs, true, opts)?)
    } else if fin.is_some() {
        Some(servo::servo(&runs, false, opts)?)
    } else {
        notes.push("no surface sweep in the runs: the servo model is kept from the base vehicle".into());
        None
    };
    let gust = if gust::gust_present(&runs) {
        let (cl, source) = match &fin {
            Some(f) => (f.cl_alpha.value, "the fin fit of these runs".to_string()),
            None => (base.fin_cl_alpha, format!("the base vehicle ({base_source})")),
        };
        Some(gust::gust(&runs, vehicle.area_fin, cl, &source, opts)?)
    } else {
        notes.push("no gust run: gust_amplitude_deg is kept from the base vehicle".into());
        None
    };
    if cavitator.is_none() && fin.is_none() && gust.is_none() {
        return Err(model::Error::Config(
            "nothing to identify: no run deflects a surface or switches the gust on; record the \
             scenarios in scenarios/characterise/"
                .into(),
        )
        .into());
    }
    let runs = runs
        .iter()
        .map(|r| RunSummary {
            path: r.path.display().to_string(),
            scenario: r.scenario.clone(),
            backend: r.backend.clone(),
            samples: r.points.len(),
            speed_m_s: r.speed,
            absolute: r.absolute,
        })
        .collect();
    Ok(Identification { runs, cavitator, fin, servo, gust, notes, base, base_source })
}
