//! Validation of a plan against the hardware limits of the tunnel and rig (a
//! configuration with defaults), and against mistakes a script can make.

use crate::expect::{Scope, Window};
use crate::timeline::{Action, SurfaceName, TIME_EPS_S};
use crate::{Loc, Plan, at_prefix, metric_info};
use model::vehicle::VehicleConfig;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Hardware and policy limits a plan must respect; angles in degrees as a person writes them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanLimits {
    /// Largest |θ_ref|, degrees.
    pub theta_ref_max_deg: f64,
    /// Largest |fin offset|, degrees; absent: the vehicle's fin limit.
    pub fin_offset_max_deg: Option<f64>,
    /// Longest run, s.
    pub duration_max_s: f64,
    /// Most points in one sweep.
    pub sweep_points_max: usize,
    /// Recording rate range, Hz.
    pub record_rate_min_hz: f64,
    pub record_rate_max_hz: f64,
    /// Gust generator frequency range, Hz.
    pub gust_freq_min_hz: f64,
    pub gust_freq_max_hz: f64,
    /// Largest gust amplitude, degrees.
    pub gust_amplitude_max_deg: f64,
}

impl Default for PlanLimits {
    fn default() -> Self {
        Self {
            theta_ref_max_deg: 15.0,
            fin_offset_max_deg: None,
            duration_max_s: 600.0,
            sweep_points_max: 1000,
            record_rate_min_hz: 1.0,
            record_rate_max_hz: 1000.0,
            gust_freq_min_hz: 0.05,
            gust_freq_max_hz: 10.0,
            gust_amplitude_max_deg: 5.0,
        }
    }
}

/// One thing wrong with a plan (or, as a warning, suspicious), and where the script asked
/// for it when known.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Violation {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<Loc>,
    pub message: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", at_prefix(&self.at), self.message)
    }
}

/// Every violation of `limits` by `plan`, in the order of the plan.
pub fn violations(plan: &Plan, limits: &PlanLimits) -> Vec<Violation> {
    let mut out = Vec::new();
    let mut bad = |at: &Option<Loc>, message: String| out.push(Violation { at: at.clone(), message });
    let c = &plan.config;
    let tl = &plan.timeline;

    if !(tl.duration_s.is_finite() && tl.duration_s > 0.0) {
        bad(&tl.end_at, format!("the run lasts {} s; it must last more than 0 s", tl.duration_s));
    } else if tl.duration_s > limits.duration_max_s {
        bad(
            &tl.end_at,
            format!(
                "the run lasts {} s, longer than the limit of {} s",
                tl.duration_s, limits.duration_max_s
            ),
        );
    }
    if let Some(r) = &c.requires
        && r.backend != c.backend
    {
        let need = r.backend.name();
        bad(
            &r.at,
            format!(
                "the scenario requires(\"{need}\") but would fly on {}: give backend(\"{need}\") or run it with \
                 --backend {need}; a card meant for the {need} is not flown elsewhere",
                c.backend.name()
            ),
        );
    }
    if !(limits.record_rate_min_hz..=limits.record_rate_max_hz).contains(&c.record_rate_hz) {
        bad(
            &None,
            format!(
                "record rate {} Hz is outside {}..={} Hz",
                c.record_rate_hz, limits.record_rate_min_hz, limits.record_rate_max_hz
            ),
        );
    }
    if let Some(v) = c.tunnel_speed_m_s.filter(|v| !(v.is_finite() && *v > 0.0)) {
        bad(&None, format!("tunnel speed must be > 0 m/s, got {v}"));
    }
    if let Some(s) = &plan.sweep
        && s.points.len() > limits.sweep_points_max
    {
        bad(
            &None,
            format!(
                "the sweep has {} points, more than the limit of {}",
                s.points.len(),
                limits.sweep_points_max
            ),
        );
    }

    if let Err(e) = model::controller::Controller::load(&c.controller) {
        bad(&None, format!("controller: {e}"));
    }
    // The vehicle of the plan and of every sweep point must load and build.
    let surface_limits = vehicle_limits(plan, &mut bad);
    let fin_max = limits.fin_offset_max_deg.or(surface_limits.map(|l| l.0));
    let cav_max = surface_limits.map(|l| l.1);

    // A relaxed limit is judged against the envelope that applies: each vehicle's file (the rig's
    // limits, known only where the run flies, are applied there: docs/verdicts.md).
    if let Some(change) = tl.envelope.as_ref() {
        let mut seen = std::collections::BTreeSet::new();
        for p in plan.points() {
            if !seen.insert(p.config.vehicle.clone()) {
                continue;
            }
            let file = VehicleConfig::load(&p.config.vehicle).ok();
            let defaults =
                crate::EnvelopeDefaults::derive(file.as_ref().and_then(|v| v.envelope.as_ref()), None);
            if let Err(e) = crate::Envelope::with_defaults(&defaults, Some(change)) {
                bad(&change.at, e.to_string());
                break;
            }
        }
    }

    let mut last_t = 0.0;
    for e in &tl.events {
        let when = format!("at {:.3} s", e.t_s);
        if !e.t_s.is_finite() || e.t_s < last_t - TIME_EPS_S || e.t_s > tl.duration_s + TIME_EPS_S {
            bad(&e.at, format!("event {when} is out of order or outside the run"));
        }
        last_t = e.t_s;
        match &e.action {
            Action::PitchRef { theta_ref_rad: v } | Action::PitchRamp { to_rad: v, .. } => {
                let deg = v.to_degrees();
                if !within(deg, limits.theta_ref_max_deg) {
                    let hint = if deg.abs() > 45.0 {
                        " (angles are in radians: write deg(5.0) for 5°)"
                    } else {
                        ""
                    };
                    bad(
                        &e.at,
                        format!(
                            "pitch reference {deg:.3}° {when} is beyond ±{}°{hint}",
                            limits.theta_ref_max_deg
                        ),
                    );
                }
            }
            Action::GustOn { freq_hz, amplitude_rad, phase_rad } => {
                if !(phase_rad.is_finite() && phase_rad.abs() <= std::f64::consts::TAU) {
                    let hint = if phase_rad.is_finite() {
                        format!(" (angles are in radians: write deg({phase_rad}) for {phase_rad}°)")
                    } else {
                        String::new()
                    };
                    bad(
                        &e.at,
                        format!(
                            "gust phase {phase_rad} rad {when} is beyond one cycle, ±360° (±2π rad){hint}"
                        ),
                    );
                } else if *phase_rad != 0.0 && c.backend == crate::Backend::Rig {
                    bad(
                        &e.at,
                        format!(
                            "gust phase {:.3}° {when}: the rig's gust generator starts at phase 0 (its link \
                             carries no phase, docs/rig-protocol.md); shift gust_on in time instead",
                            phase_rad.to_degrees()
                        ),
                    );
                }
                if !(limits.gust_freq_min_hz..=limits.gust_freq_max_hz).contains(freq_hz) {
                    bad(
                        &e.at,
                        format!(
                            "gust frequency {freq_hz} Hz {when} is outside {}..={} Hz",
                            limits.gust_freq_min_hz, limits.gust_freq_max_hz
                        ),
                    );
                }
                if let Some(a) = amplitude_rad.map(f64::to_degrees)
                    && !(a >= 0.0 && within(a, limits.gust_amplitude_max_deg))
                {
                    let hint = if a > 45.0 { " (angles are in radians: write deg(1.0) for 1°)" } else { "" };
                    bad(
                        &e.at,
                        format!(
                            "gust amplitude {a:.3}° {when} is beyond {}°{hint}",
                            limits.gust_amplitude_max_deg
                        ),
                    );
                }
            }
            Action::FinOffset { offset_rad } => {
                let deg = offset_rad.to_degrees();
                if let Some(max) = fin_max
                    && !within(deg, max)
                {
                    bad(&e.at, format!("fin offset {deg:.3}° {when} is beyond the fin limit ±{max}°"));
                }
            }
            Action::CavTo { rad } => {
                let deg = rad.to_degrees();
                if let Some(max) = cav_max
                    && !within(deg, max)
                {
                    bad(&e.at, format!("cavitator command {deg:.3}° {when} is beyond the limit ±{max}°"));
                }
            }
            Action::SurfaceSine { surface, amplitude_rad, freq_hz, cycles } => {
                if !(freq_hz.is_finite() && *freq_hz > 0.0 && cycles.is_finite() && *cycles > 0.0) {
                    bad(
                        &e.at,
                        format!("sine {when}: frequency {freq_hz} Hz and cycles {cycles} must be > 0"),
                    );
                }
                let state = tl.state_at(e.t_s - TIME_EPS_S);
                let (level, max) = match surface {
                    SurfaceName::Cav => (state.cav_rad, cav_max),
                    SurfaceName::Fin => (state.fin_offset_rad, fin_max),
                };
                let peak = (level.abs() + amplitude_rad.abs()).to_degrees();
                if let Some(max) = max
                    && !within(peak, max)
                {
                    bad(
                        &e.at,
                        format!(
                            "{} sine {when} reaches {peak:.3}°, beyond the limit ±{max}°",
                            surface.name()
                        ),
                    );
                }
            }
            Action::GustOff | Action::Segment { .. } => {}
        }
        let open_loop_only = matches!(e.action, Action::CavTo { .. } | Action::SurfaceSine { .. });
        if open_loop_only && !tl.open_loop {
            bad(&e.at, format!("a surface command {when} needs an open-loop plan (call open_loop() first)"));
        }
        if tl.open_loop && matches!(e.action, Action::PitchRef { .. } | Action::PitchRamp { .. }) {
            bad(&e.at, format!("a pitch reference {when} in an open-loop plan: no controller follows it"));
        }
    }

    for x in &plan.expectations {
        let Some(info) = metric_info(&x.metric) else {
            bad(&x.at, format!("unknown metric '{}'", x.metric));
            continue;
        };
        if crate::metrics::is_predicted(&x.metric) && x.scope != Scope::Run {
            bad(
                &x.at,
                format!(
                    "{} is a figure of the run's predicted loop (docs/model.md §10), one per run: check it with \
                     expect(…), not in a segment or a step",
                    x.metric
                ),
            );
            continue;
        }
        if crate::metrics::is_predicted(&x.metric) && tl.open_loop {
            bad(
                &x.at,
                format!("{} is a figure of the controller's loop, and an open-loop plan has none", x.metric),
            );
            continue;
        }
        let (steps, gust) = match &x.scope {
            Scope::Run => {
                (!tl.steps.is_empty(), tl.events.iter().any(|e| matches!(e.action, Action::GustOn { .. })))
            }
            Scope::Segment(label) => match tl.segment(label) {
                None => {
                    bad(&x.at, format!("expectation on unknown segment '{label}'"));
                    continue;
                }
                Some(s) => (
                    tl.steps.iter().any(|st| st.segment.as_deref() == Some(label)),
                    tl.state_at(s.start_s).gust.is_some()
                        || tl.events.iter().any(|e| {
                            matches!(e.action, Action::GustOn { .. }) && e.t_s >= s.start_s && e.t_s < s.end_s
                        }),
                ),
            },
            Scope::Step(i) => {
                if !info.per_step {
                    let per_step: Vec<&str> =
                        crate::METRIC_NAMES.iter().filter(|m| m.per_step).map(|m| m.name).collect();
                    bad(
                        &x.at,
                        format!(
                            "{} is not a per-step metric: a step's check takes one of {}",
                            x.metric,
                            per_step.join(", ")
                        ),
                    );
                    continue;
                }
                if *i >= tl.steps.len() {
                    bad(
                        &x.at,
                        format!(
                            "step index {i} is out of range: the run has {} pitch step{} (0 to {})",
                            tl.steps.len(),
                            if tl.steps.len() == 1 { "" } else { "s" },
                            tl.steps.len().saturating_sub(1)
                        ),
                    );
                    continue;
                }
                (true, false)
            }
        };
        if info.per_step && !steps {
            bad(&x.at, format!("{} needs a pitch step, and none starts in its scope", x.metric));
        }
        if x.metric.starts_with("gust_") && !gust {
            bad(&x.at, format!("{} needs the gust generator on, and it never is in its scope", x.metric));
        }
    }

    for a in &plan.assertions {
        match &a.window {
            Window::Segment { label, .. } if tl.segment(label).is_none() => {
                bad(&a.at, format!("assertion on unknown segment '{label}'"));
            }
            Window::EachStep { .. } if tl.steps.is_empty() => {
                bad(&a.at, "assertion after each step, but the run has no pitch step".to_string());
            }
            w @ Window::EachStep { .. } => {
                let covered: Vec<usize> = w.intervals(tl).iter().filter_map(|i| i.step).collect();
                let empty: Vec<String> = tl
                    .steps
                    .iter()
                    .filter(|s| !covered.contains(&s.index))
                    .map(|s| s.index.to_string())
                    .collect();
                if !empty.is_empty() {
                    bad(
                        &a.at,
                        format!("the window is empty for step(s) {} (they end too soon)", empty.join(", ")),
                    );
                }
            }
            w => {
                if w.intervals(tl).is_empty() {
                    let what = match w {
                        Window::Between { from_s, to_s } => format!("{from_s}–{to_s} s"),
                        Window::Segment { label, after_s } => {
                            let end = tl.segment(label).map_or(0.0, |g| g.end_s - g.start_s);
                            format!("{after_s} s into segment '{label}', which lasts {end} s")
                        }
                        _ => "the run".into(),
                    };
                    bad(
                        &a.at,
                        format!(
                            "the assertion's window ({what}) is empty: the run ends at {} s",
                            tl.duration_s
                        ),
                    );
                }
            }
        }
    }
    // Each parameter set's own timeline and checks, named by its parameters.
    if let Some(s) = &plan.sweep {
        for (i, v) in s.variants.iter().enumerate() {
            let shown =
                s.points.iter().find(|p| p.variant == Some(i)).map(|p| {
                    p.params().iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(", ")
                });
            let one = Plan {
                timeline: v.timeline.clone(),
                expectations: v.expectations.clone(),
                assertions: v.assertions.clone(),
                sweep: None,
                ..plan.clone()
            };
            for mut x in violations(&one, limits) {
                if !out.contains(&x) {
                    x.message = format!("{} (with {})", x.message, shown.clone().unwrap_or_default());
                    out.push(x);
                }
            }
        }
    }
    out
}

/// |x| ≤ max, and false for NaN.
fn within(x: f64, max: f64) -> bool {
    x.abs().partial_cmp(&max).is_some_and(|o| o.is_le())
}

/// Loads the vehicle of the plan and of each sweep point; returns the smallest fin and
/// cavitator limits, degrees.
fn vehicle_limits(plan: &Plan, bad: &mut impl FnMut(&Option<Loc>, String)) -> Option<(f64, f64)> {
    let base = match VehicleConfig::load(&plan.config.vehicle) {
        Ok(v) => v,
        Err(e) => {
            bad(&None, format!("vehicle: {e}"));
            return None;
        }
    };
    let mut limit: Option<(f64, f64)> = None;
    for p in plan.points() {
        let which = p.point.as_ref().map(|pt| format!("sweep point {}: ", pt.index)).unwrap_or_default();
        match p.config.apply_vehicle(&base).and_then(|v| v.build()) {
            Ok(v) => {
                let (f, c) = (v.config.fin_limit_deg, v.config.cav_limit_deg);
                limit = Some(limit.map_or((f, c), |(lf, lc)| (lf.min(f), lc.min(c))));
            }
            Err(e) => bad(&None, format!("{which}{e}")),
        }
    }
    limit
}
