//! The `analyze` report: trim, linear model and modes of a vehicle (docs/model.md §4–§5), as
//! JSON for tools and as text for a person. Later sections (loop analysis) add keys.

use crate::Result;
use crate::analysis::{LoopReport, LoopSetup, analyze_loop};
use crate::controller::Controller;
use crate::linearize::{LinearModel, Mode, linearize};
use crate::trim::{Trim, TrimMode, trim};
use crate::vehicle::Vehicle;
use serde_json::{Value, json};
use std::fmt::Write;

/// Everything `hssv analyze` reports about a vehicle at a trim point.
pub struct Analysis {
    pub vehicle: Vehicle,
    pub trim: Trim,
    pub linear: LinearModel,
    /// The eigenvalues of the linear model with frequency and damping.
    pub modes: Vec<Mode>,
    /// The loop analysis of a controller on this linear model (docs/model.md §10), when asked for.
    pub loop_report: Option<LoopReport>,
}

impl Analysis {
    /// Trims and linearises `vehicle` in `mode`.
    pub fn new(vehicle: Vehicle, mode: TrimMode) -> Result<Self> {
        let trim = trim(&vehicle, mode)?;
        let linear = linearize(&vehicle, &trim);
        let modes = linear.modes()?;
        Ok(Self { vehicle, trim, linear, modes, loop_report: None })
    }

    /// Adds the loop analysis of `controller` with `setup` (JSON key `loop`).
    pub fn with_controller(mut self, controller: &Controller, setup: &LoopSetup) -> Result<Self> {
        self.loop_report = Some(analyze_loop(&self.linear, controller, setup)?);
        Ok(self)
    }

    /// One JSON object with keys `vehicle`, `trim` and `linear` (A, B, eigenvalues as [re, im]),
    /// and `loop` when a controller was analysed.
    pub fn to_json(&self) -> Value {
        let t = &self.trim;
        let l = &self.linear;
        let rows = |m: &dyn Fn(usize, usize) -> f64, r: usize, c: usize| -> Vec<Vec<f64>> {
            (0..r).map(|i| (0..c).map(|j| m(i, j)).collect()).collect()
        };
        let modes = &self.modes;
        let mut out = json!({
            "vehicle": self.vehicle.config.name,
            "trim": {
                "mode": t.mode,
                "state": {"u_m_s": t.state.u, "w_m_s": t.state.w, "q_rad_s": t.state.q, "theta_rad": t.state.theta},
                "cav_rad": t.surfaces.cav, "fin_rad": t.surfaces.fin,
                "cav_deg": t.surfaces.cav.to_degrees(), "fin_deg": t.surfaces.fin.to_degrees(),
                "thrust_n": t.thrust,
                "eq": {"x_n": t.eq.x, "z_n": t.eq.z, "m_nm": t.eq.m},
            },
            "linear": {
                "states": ["u", "w", "q", "theta"],
                "inputs": ["cav", "fin"],
                "A": rows(&|i, j| l.a[(i, j)], 4, 4),
                "B": rows(&|i, j| l.b[(i, j)], 4, 2),
                "B_gust": l.b_gust.iter().copied().collect::<Vec<_>>(),
                "B_F": rows(&|i, j| l.b_force[(i, j)], 4, 2),
                "force_gain": rows(&|i, j| l.force_gain[(i, j)], 2, 2),
                "eigenvalues": modes.iter().map(|m| [m.eigenvalue.re, m.eigenvalue.im]).collect::<Vec<_>>(),
                "modes": modes.iter().map(|m| json!({
                    "eigenvalue": [m.eigenvalue.re, m.eigenvalue.im],
                    "natural_frequency_rad_s": m.natural_frequency_rad_s,
                    "natural_frequency_hz": m.natural_frequency_rad_s / std::f64::consts::TAU,
                    "damping": m.damping,
                })).collect::<Vec<_>>(),
            },
        });
        if let Some(r) = &self.loop_report {
            out["loop"] = serde_json::to_value(r).unwrap_or(Value::Null);
        }
        out
    }

    /// The same report laid out for a terminal.
    pub fn to_text(&self) -> String {
        let t = &self.trim;
        let l = &self.linear;
        let mut s = String::new();
        let mode = match t.mode {
            TrimMode::Free => "free",
            TrimMode::Supported => "supported",
        };
        let _ = writeln!(s, "vehicle {}  trim {mode}", self.vehicle.config.name);
        let _ = writeln!(
            s,
            "  u = {:.3} m/s  θ0 = {:.2}°  δc0 = {:.3}°  δf0 = {:.3}°  thrust = {:.4} N",
            t.state.u,
            t.state.theta.to_degrees(),
            t.surfaces.cav.to_degrees(),
            t.surfaces.fin.to_degrees(),
            t.thrust
        );
        let _ = writeln!(
            s,
            "  equilibrium loads X_eq = {:.4} N  Z_eq = {:.4} N  M_eq = {:.5} N m",
            t.eq.x, t.eq.z, t.eq.m
        );
        let _ = writeln!(s, "\nA (states u, w, q, θ)");
        for i in 0..4 {
            let _ = writeln!(s, "  {}", (0..4).map(|j| format!("{:>12.6}", l.a[(i, j)])).collect::<String>());
        }
        let _ = writeln!(s, "B (inputs δc, δf)");
        for i in 0..4 {
            let _ = writeln!(s, "  {}", (0..2).map(|j| format!("{:>12.6}", l.b[(i, j)])).collect::<String>());
        }
        let _ = writeln!(s, "\nmodes          eigenvalue        ωn (rad/s)   f (Hz)   damping");
        for m in &self.modes {
            let _ = writeln!(
                s,
                "  {:>10.6} {:>+11.6}j   {:>10.4}  {:>7.4}   {:>7.4}",
                m.eigenvalue.re,
                m.eigenvalue.im,
                m.natural_frequency_rad_s,
                m.natural_frequency_rad_s / std::f64::consts::TAU,
                m.damping
            );
        }
        if let Some(r) = &self.loop_report {
            let _ = write!(s, "\n{}", r.to_text());
        }
        s
    }
}
