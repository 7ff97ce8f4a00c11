//! The pre-run gate of a rig run (design decision 6 (ARCHITECTURE.md)): never skipped for the rig, never
//! needed for a simulation. Before anything moves: the plan within the configured limits,
//! the controller's predicted loop (docs/model.md §10) stable with margins above the floors. After
//! connecting: the tare taken with the surfaces neutral and the gust off must leave
//! readings near zero, and the tunnel speed the rig reports must match the plan.
//! A refusal is an error that gives the figures.

use model::analysis::{LoopReport, LoopSetup, analyze_loop};
use model::controller::Controller;
use model::error::{Result, config_err};
use model::linearize::linearize;
use model::trim::Trim;
use model::vehicle::Vehicle;
use plan::{Plan, PlanLimits, violations};
use serde::{Deserialize, Serialize};
use sim::transducer::Wrench;

/// The gate's thresholds; every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GateConfig {
    /// Smallest gain margin of either loop, dB (default 6).
    pub min_gain_margin_db: f64,
    /// Smallest phase margin of either loop, degrees (default 30).
    pub min_phase_margin_deg: f64,
    /// Servo and delay the predicted loop is analysed with (docs/model.md §10 defaults).
    #[serde(rename = "loop")]
    pub loop_setup: LoopSetup,
    /// How long the tared readings are checked after the tare, s (default 0.1).
    pub tare_check_s: f64,
    /// Largest mean |F| after the tare, N (default 0.5).
    pub tare_max_force_n: f64,
    /// Largest mean |T| after the tare, N m (default 0.05).
    pub tare_max_torque_nm: f64,
    /// Largest |reported − planned| tunnel speed, m/s (default 0.1).
    pub speed_tolerance_m_s: f64,
    /// The plan limits of the tunnel (default the library's).
    pub plan: PlanLimits,
    /// The pre-run probe's cavitator doublet: its amplitude about neutral, degrees (default 1).
    pub probe_amplitude_deg: f64,
    /// How long the probe holds each side of the doublet, s (default 0.1).
    pub probe_hold_s: f64,
}

impl Default for GateConfig {
    fn default() -> Self {
        Self {
            min_gain_margin_db: 6.0,
            min_phase_margin_deg: 30.0,
            loop_setup: LoopSetup::default(),
            tare_check_s: 0.1,
            tare_max_force_n: 0.5,
            tare_max_torque_nm: 0.05,
            speed_tolerance_m_s: 0.1,
            plan: PlanLimits::default(),
            probe_amplitude_deg: 1.0,
            probe_hold_s: 0.1,
        }
    }
}

impl GateConfig {
    /// Checks the values, naming the field.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("gate.min_gain_margin_db", self.min_gain_margin_db),
            ("gate.min_phase_margin_deg", self.min_phase_margin_deg),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(config_err(format!("rig: {name} must be a finite number >= 0, got {v}")));
            }
        }
        for (name, v) in [
            ("gate.tare_check_s", self.tare_check_s),
            ("gate.tare_max_force_n", self.tare_max_force_n),
            ("gate.tare_max_torque_nm", self.tare_max_torque_nm),
            ("gate.speed_tolerance_m_s", self.speed_tolerance_m_s),
            ("gate.probe_amplitude_deg", self.probe_amplitude_deg),
            ("gate.probe_hold_s", self.probe_hold_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(config_err(format!("rig: {name} must be a finite number > 0, got {v}")));
            }
        }
        if self.probe_amplitude_deg > 10.0 || self.probe_hold_s > 2.0 {
            return Err(config_err(format!(
                "rig: gate.probe_amplitude_deg must be at most 10° and gate.probe_hold_s at most 2 s, got {}° and {} s",
                self.probe_amplitude_deg, self.probe_hold_s
            )));
        }
        if !(self.loop_setup.delay_s.is_finite() && self.loop_setup.delay_s >= 0.0) {
            return Err(config_err(format!(
                "rig: gate.loop.delay_s must be >= 0, got {}",
                self.loop_setup.delay_s
            )));
        }
        Ok(())
    }
}

/// Gain margin ratio → dB (None: the loop never crosses, an infinite margin).
fn db(gm: Option<f64>) -> Option<f64> {
    gm.map(|g| 20.0 * g.log10())
}

fn fmt(v: Option<f64>, unit: &str) -> String {
    v.map_or("∞".to_string(), |v| format!("{v:.2}{unit}"))
}

/// Before anything is connected: the plan within the rig's limits (the campaign calls this
/// for every rig point). A refusal lists every violation.
pub fn check_plan(plan: &Plan, cfg: &GateConfig) -> Result<()> {
    let v = violations(plan, &cfg.plan);
    if v.is_empty() {
        return Ok(());
    }
    let list: Vec<String> = v.iter().map(|x| x.to_string()).collect();
    Err(config_err(format!(
        "pre-run gate refused the rig run: the plan is outside the rig's limits: {}",
        list.join("; ")
    )))
}

/// Before anything is connected: a limit the script widened must not pass the rig's tighter one
/// without its reason, or the run would fly only to have its envelope judged `error` after it
/// (docs/model.md §12). `defaults` are the run's (the vehicle file's, the rig's where tighter).
pub fn check_envelope(plan: &Plan, defaults: &plan::EnvelopeDefaults) -> Result<()> {
    match plan::Envelope::with_defaults(defaults, plan.timeline.envelope.as_ref()) {
        Ok(_) => Ok(()),
        Err(e) => Err(config_err(format!("pre-run gate refused the rig run: {e}"))),
    }
}

/// Before anything is connected: the controller's predicted loop (docs/model.md §10) on the run's
/// vehicle and trim. Returns a one-line summary of the figures (for the run's events).
pub fn check_loop(
    vehicle: &Vehicle,
    trim: &Trim,
    controller: &Controller,
    cfg: &GateConfig,
) -> Result<String> {
    let report = analyze_loop(&linearize(vehicle, trim), controller, &cfg.loop_setup)?;
    check_margins(&report, cfg)
}

/// The transport delay the margins can absorb: the largest loop delay keeping both loops'
/// margins at or above the floors (a doubling search from 5 ms, then bisection to 1 ms, at
/// most 1.28 s beyond `[gate.loop] delay_s`), minus the delay the gate analysed. A measured
/// transport delay above it would erode the margins below the floors (docs/model.md §10).
/// Remembered per process for the same vehicle, trim, controller and gate (each analysis
/// takes a while; a campaign of rig runs flies the same controller again and again).
pub fn delay_budget(
    vehicle: &Vehicle,
    trim: &Trim,
    controller: &Controller,
    cfg: &GateConfig,
) -> Result<f64> {
    static KNOWN: std::sync::Mutex<Vec<(String, f64)>> = std::sync::Mutex::new(Vec::new());
    let key = format!("{:?}|{:?}|{:?}|{:?}", vehicle.config, trim, controller, cfg);
    let known = |k: &str| {
        let m = KNOWN.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        m.iter().find(|(key, _)| key == k).map(|(_, v)| *v)
    };
    if let Some(b) = known(&key) {
        return Ok(b);
    }
    let lin = linearize(vehicle, trim);
    let base = cfg.loop_setup.delay_s;
    let ok = |extra: f64| -> Result<bool> {
        let setup = LoopSetup { delay_s: base + extra, ..cfg.loop_setup };
        Ok(check_margins(&analyze_loop(&lin, controller, &setup)?, cfg).is_ok())
    };
    let budget = if !ok(0.0)? {
        0.0
    } else {
        let (mut lo, mut hi) = (0.0, 0.005);
        while hi < 1.28 && ok(hi)? {
            (lo, hi) = (hi, hi * 2.0);
        }
        if hi >= 1.28 && ok(hi)? {
            hi
        } else {
            while hi - lo > 1e-3 {
                let mid = 0.5 * (lo + hi);
                if ok(mid)? { lo = mid } else { hi = mid }
            }
            lo
        }
    };
    let mut m = KNOWN.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if m.len() >= 64 {
        m.clear();
    }
    m.push((key, budget));
    Ok(budget)
}

/// Margins of both loops against the floors; the summary, or a refusal with every figure.
pub fn check_margins(r: &LoopReport, cfg: &GateConfig) -> Result<String> {
    let loops = [("inner", r.inner.stable, r.inner.margins), ("outer", r.outer.stable, r.outer.margins)];
    let mut figures = Vec::new();
    let mut bad = Vec::new();
    for (name, stable, m) in loops {
        let (gm, pm) = (db(m.gain_margin), m.phase_margin_deg);
        figures.push(format!(
            "{name} loop {}: gain margin {}, phase margin {}",
            if stable { "stable" } else { "UNSTABLE" },
            fmt(gm, " dB"),
            fmt(pm, "°")
        ));
        if !stable {
            bad.push(format!("the {name} loop is predicted unstable"));
        }
        if let Some(g) = gm.filter(|g| g.is_nan() || *g < cfg.min_gain_margin_db) {
            bad.push(format!(
                "{name} gain margin {g:.2} dB is below the floor {} dB",
                cfg.min_gain_margin_db
            ));
        }
        if let Some(p) = pm.filter(|p| p.is_nan() || *p < cfg.min_phase_margin_deg) {
            bad.push(format!("{name} phase margin {p:.2}° is below the floor {}°", cfg.min_phase_margin_deg));
        }
    }
    let summary = format!(
        "controller {} ({}): {}",
        r.controller,
        &r.controller_hash[..r.controller_hash.len().min(12)],
        figures.join("; ")
    );
    if bad.is_empty() {
        Ok(format!("gate: {summary}"))
    } else {
        Err(config_err(format!("pre-run gate refused the rig run: {} ({summary})", bad.join("; "))))
    }
}

/// The mean tared reading over the check window must be near zero.
pub fn check_tare(mean: &Wrench, cfg: &GateConfig) -> Result<String> {
    let (f, t) = (mean.force.norm(), mean.torque.norm());
    let figures = format!(
        "tared reading |F| = {f:.3} N (limit {} N), |T| = {t:.4} N m (limit {} N m)",
        cfg.tare_max_force_n, cfg.tare_max_torque_nm
    );
    if f <= cfg.tare_max_force_n && t <= cfg.tare_max_torque_nm {
        Ok(format!("gate: {figures}"))
    } else {
        Err(config_err(format!(
            "pre-run gate refused the rig run: the tare did not zero the transducer with the surfaces neutral and the gust off: {figures}"
        )))
    }
}

/// The probe's loop delay against the allowance the margins give (docs/rig-protocol.md §3):
/// refused, with both figures, when beyond it, when the forces did not follow the probe's
/// deflections (no trusted estimate), or when the probe tripped the monitor. Returns the
/// summary event and the figures (the run's estimate is compared with them).
pub fn check_probe(
    probe: std::result::Result<Option<crate::loop_delay::ProbeReport>, sim::safety::Trip>,
    allowance: std::time::Duration,
    cfg: &GateConfig,
) -> Result<(String, crate::loop_delay::ProbeReport)> {
    let refused = "pre-run gate refused the rig run";
    let allow_ms = allowance.as_secs_f64() * 1e3;
    let analysed_ms = cfg.loop_setup.delay_s * 1e3;
    let p = match probe {
        Err(trip) => return Err(config_err(format!("{refused}: during the delay probe: {trip}"))),
        Ok(None) => {
            return Err(config_err(format!(
                "{refused}: the delay probe got no link round trip, so the loop delay cannot be measured"
            )));
        }
        Ok(Some(p)) => p,
    };
    let trusted = crate::loop_delay::Lag {
        steps: 0,
        rho: p.rho,
        excitation: p.excitation_deg.to_radians(),
        gain: p.gain,
        contrast: 0.0,
    }
    .trusted();
    if !trusted {
        return Err(config_err(format!(
            "{refused}: the delay probe's forces did not follow its deflections (|ρ| = {:.2}, at least {}; \
             deflection {:.3}° rms, at least {:.3}°), so the loop delay cannot be measured: is the servo or the \
             transducer connected? (gate.probe_amplitude_deg = {})",
            p.rho,
            crate::loop_delay::MIN_RHO,
            p.excitation_deg,
            crate::loop_delay::MIN_EXCITATION_RAD.to_degrees(),
            cfg.probe_amplitude_deg
        )));
    }
    if p.delay_ms() > allow_ms {
        return Err(config_err(format!(
            "{refused}: the delay probe measured a {p}; the margins allow {allow_ms:.1} ms beyond the analysed \
             {analysed_ms:.0} ms"
        )));
    }
    let summary = format!(
        "gate: delay probe: {p}; the margins allow {allow_ms:.1} ms beyond the analysed {analysed_ms:.0} ms"
    );
    Ok((summary, p))
}

/// The rig's tunnel speed against the plan's.
pub fn check_speed(reported: Option<f64>, planned: f64, cfg: &GateConfig) -> Result<String> {
    match reported.filter(|v| v.is_finite()) {
        None => Err(config_err(format!(
            "pre-run gate refused the rig run: the rig does not report the tunnel speed (planned {planned} m/s)"
        ))),
        Some(v) if (v - planned).abs() <= cfg.speed_tolerance_m_s => Ok(format!(
            "gate: tunnel speed {v:.3} m/s, planned {planned} m/s (tolerance {} m/s)",
            cfg.speed_tolerance_m_s
        )),
        Some(v) => Err(config_err(format!(
            "pre-run gate refused the rig run: the tunnel runs at {v:.3} m/s, the plan needs {planned} m/s (tolerance ±{} m/s)",
            cfg.speed_tolerance_m_s
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn the_reference_controller_passes_and_floors_above_its_margins_refuse_with_figures() {
        let v = Vehicle::load("tunnel-scale-2015").unwrap();
        let t = model::trim::trim(&v, model::trim::TrimMode::Supported).unwrap();
        let c = Controller::load("reference").unwrap();
        let r = analyze_loop(&linearize(&v, &t), &c, &LoopSetup::default()).unwrap();
        let ok = check_margins(&r, &GateConfig::default()).unwrap();
        assert!(ok.contains("outer loop stable"), "{ok}");
        let strict = GateConfig { min_phase_margin_deg: 179.0, ..GateConfig::default() };
        let e = check_margins(&r, &strict).unwrap_err().to_string();
        assert!(e.contains("phase margin") && e.contains("below the floor 179°"), "{e}");
    }

    #[test]
    fn the_delay_budget_is_where_a_margin_meets_its_floor() {
        let v = Vehicle::load("tunnel-scale-2015").unwrap();
        let t = model::trim::trim(&v, model::trim::TrimMode::Supported).unwrap();
        let c = Controller::load("reference").unwrap();
        let cfg = GateConfig::default();
        let b = delay_budget(&v, &t, &c, &cfg).unwrap();
        eprintln!("delay budget of the reference controller: {:.1} ms", b * 1e3);
        assert!(b > 0.0 && b < 1.0, "{b}");
        assert_eq!(delay_budget(&v, &t, &c, &cfg).unwrap(), b, "remembered");
        let at = |extra: f64| {
            let setup = LoopSetup { delay_s: cfg.loop_setup.delay_s + extra, ..cfg.loop_setup };
            check_margins(&analyze_loop(&linearize(&v, &t), &c, &setup).unwrap(), &cfg).is_ok()
        };
        assert!(at(b) && !at(b + 0.002), "the budget {b} s is the edge");
    }

    #[test]
    fn tare_and_speed_checks_refuse_with_the_figures() {
        let cfg = GateConfig::default();
        let small = Wrench { force: Vector3::new(0.01, 0.0, 0.02), torque: Vector3::zeros() };
        assert!(check_tare(&small, &cfg).is_ok());
        let big = Wrench { force: Vector3::new(0.0, 0.0, 3.0), torque: Vector3::zeros() };
        assert!(check_tare(&big, &cfg).unwrap_err().to_string().contains("|F| = 3.000 N"));
        assert!(check_speed(Some(4.41), 4.39, &cfg).is_ok());
        let e = check_speed(Some(5.0), 4.39, &cfg).unwrap_err().to_string();
        assert!(e.contains("5.000 m/s") && e.contains("4.39 m/s"), "{e}");
        assert!(check_speed(None, 4.39, &cfg).is_err());
    }
}
