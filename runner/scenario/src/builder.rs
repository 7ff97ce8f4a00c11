//! The plan under construction while a script runs: a clock, the current reference,
//! and checks of every call's arguments. `finish` turns it into a [`Plan`].

use crate::montecarlo::{Dist, sample_table};
use plan::{
    Action, Assertion, Backend, BoundOp, Comparison, Event, Expectation, Loc, Plan, SWEEP_CONFIG_KEYS, Scope,
    Signal, SignalBound, SurfaceName, Sweep, SweepAxis, SweepTable, TableKind, Tolerance, Window,
    check_override, is_param_name, metric_info, metric_name_list,
};
use serde_json::Value;
use std::collections::BTreeMap;

/// A failure while building: the message, and where the script asked for it.
pub(crate) type Failure = (Option<Loc>, String);

/// The functions that choose a run setting a parameter may not change (docs: scenarios/README.md).
const CONFIG_CALLS: &[&str] = &[
    "vehicle",
    "controller",
    "backend",
    "requires",
    "record",
    "trim_mode",
    "tunnel_speed",
    "seed",
    "record_rate",
];

/// Hard caps that keep a script's plan finite (hardware limits come later, in validation).
#[derive(Clone, Copy, Debug)]
pub(crate) struct BuildCaps {
    pub max_events: usize,
    pub max_sweep_points: usize,
}

/// A `monte_carlo(n, …)` call: the count, each setting's distribution, where it was called.
type MonteCarloCall = (usize, Vec<(String, Dist)>, Loc);

/// The mutable state behind the script's functions.
pub(crate) struct PlanBuilder {
    plan: Plan,
    caps: BuildCaps,
    clock_s: f64,
    theta_ref: f64,
    gust_on: bool,
    axes: Vec<(SweepAxis, Loc)>,
    /// Paired sweeps (`sweep_zip`), in script order.
    tables: Vec<(SweepTable, Loc)>,
    /// `monte_carlo(n, …)`: sampled in `finish`, once the plan's seed is known.
    monte_carlo: Option<MonteCarloCall>,
    /// The values `param` returns in this evaluation (a sweep point's), and where each
    /// parameter was declared.
    bindings: BTreeMap<String, Value>,
    params_at: Vec<(String, Loc)>,
    param_defaults: BTreeMap<String, Value>,
    /// Where `tunnel_speed` and each `set` were called, for conflict messages.
    speed_at: Option<Loc>,
    set_at: Vec<(String, Loc)>,
    segment_at: Vec<(String, Loc)>,
    /// Where `settling_band` and the campaign checks were called.
    settling_at: Option<Loc>,
    campaign_at: Vec<Loc>,
    /// The clock when `timeline.end_at`'s call ended.
    end_at_s: f64,
    /// In a sweep point's evaluation, the configuration the script built with its parameters'
    /// defaults, and where each configuration call of this evaluation was (by function name).
    base: Option<plan::RunConfig>,
    config_at: Vec<(String, Loc)>,
    /// Lines the script printed.
    pub log: Vec<String>,
}

/// Rounds a time to whole nanoseconds so that sums of holds stay exact.
fn round_ns(t: f64) -> f64 {
    (t * 1e9).round() / 1e9
}

impl PlanBuilder {
    pub(crate) fn new(name: &str, caps: BuildCaps) -> Self {
        Self {
            plan: Plan { name: name.to_string(), ..Plan::default() },
            caps,
            clock_s: 0.0,
            theta_ref: 0.0,
            gust_on: false,
            axes: Vec::new(),
            tables: Vec::new(),
            monte_carlo: None,
            bindings: BTreeMap::new(),
            params_at: Vec::new(),
            param_defaults: BTreeMap::new(),
            speed_at: None,
            set_at: Vec::new(),
            segment_at: Vec::new(),
            settling_at: None,
            campaign_at: Vec::new(),
            end_at_s: 0.0,
            base: None,
            config_at: Vec::new(),
            log: Vec::new(),
        }
    }

    /// A builder whose `param` calls return `bindings` (one sweep point's parameters); with
    /// `base` (the configuration the defaults built), a setting the parameters changed is an
    /// error at its call.
    pub(crate) fn with_bindings(
        name: &str,
        caps: BuildCaps,
        bindings: BTreeMap<String, Value>,
        base: Option<plan::RunConfig>,
    ) -> Self {
        Self { bindings, base, ..Self::new(name, caps) }
    }

    /// Notes where a configuration function was last called, for [`Self::changed_setting`].
    pub(crate) fn config_call(&mut self, function: &str, at: &Loc) {
        if CONFIG_CALLS.contains(&function) {
            self.config_at.retain(|(f, _)| f != function);
            self.config_at.push((function.to_string(), at.clone()));
        }
    }

    /// In a sweep point's evaluation, the first setting its parameters changed from the
    /// defaults' plan, at the call that set it: parameters shape the test, settings are swept by name.
    fn changed_setting(&self) -> Option<Failure> {
        let base = self.base.as_ref()?;
        let c = &self.plan.config;
        let requires = |r: &plan::RunConfig| r.requires.as_ref().map(|q| q.backend.name());
        let record = |r: &plan::RunConfig| r.record.map(|x| format!("{x:?}").to_lowercase());
        let changes: [(&str, bool, String, String); 9] = [
            ("vehicle", c.vehicle != base.vehicle, c.vehicle.clone(), base.vehicle.clone()),
            ("controller", c.controller != base.controller, c.controller.clone(), base.controller.clone()),
            ("backend", c.backend != base.backend, c.backend.name().into(), base.backend.name().into()),
            (
                "requires",
                requires(c) != requires(base),
                format!("{:?}", requires(c)),
                format!("{:?}", requires(base)),
            ),
            ("record", record(c) != record(base), format!("{:?}", record(c)), format!("{:?}", record(base))),
            ("trim_mode", c.trim != base.trim, format!("{:?}", c.trim), format!("{:?}", base.trim)),
            (
                "tunnel_speed",
                c.tunnel_speed_m_s != base.tunnel_speed_m_s,
                format!("{:?}", c.tunnel_speed_m_s),
                format!("{:?}", base.tunnel_speed_m_s),
            ),
            ("seed", c.seed != base.seed, c.seed.to_string(), base.seed.to_string()),
            (
                "record_rate",
                c.record_rate_hz != base.record_rate_hz,
                c.record_rate_hz.to_string(),
                base.record_rate_hz.to_string(),
            ),
        ];
        let (function, _, now, was) = changes.into_iter().find(|(_, changed, _, _)| *changed)?;
        let at = self.config_at.iter().find(|(f, _)| f == function).map(|(_, at)| at.clone())?;
        Some((
            Some(at),
            format!(
                "{function}: a parameter changed this setting ({now} here, {was} with the parameters' defaults); \
                 parameters may shape the timeline, the checks and the values of set(…), not the presets, backend, \
                 seed or speed: sweep those by name, like sweep(\"tunnel_speed\", [4.0, 4.39])"
            ),
        ))
    }

    /// The most points a sweep may have: the longest list a range may expand to.
    pub(crate) fn max_points(&self) -> usize {
        self.caps.max_sweep_points
    }

    /// The scenario clock, s.
    pub(crate) fn now(&self) -> f64 {
        self.clock_s
    }

    /// The current pitch reference, rad.
    pub(crate) fn theta_ref(&self) -> f64 {
        self.theta_ref
    }

    // ---- configuration ------------------------------------------------------------

    pub(crate) fn vehicle(&mut self, name: String) -> Result<(), String> {
        self.plan.config.vehicle = non_empty(name, "the vehicle preset or file")?;
        Ok(())
    }

    pub(crate) fn controller(&mut self, name: String) -> Result<(), String> {
        self.plan.config.controller = non_empty(name, "the controller preset or file")?;
        Ok(())
    }

    pub(crate) fn backend(&mut self, name: &str) -> Result<(), String> {
        self.plan.config.backend = Backend::parse(name)?;
        Ok(())
    }

    /// Declares the backend the scenario is for; validation refuses any other.
    pub(crate) fn requires(&mut self, name: &str, at: Loc) -> Result<(), String> {
        let backend = Backend::parse(name)?;
        self.plan.config.requires = Some(plan::Requires { backend, at: Some(at) });
        Ok(())
    }

    pub(crate) fn record(&mut self, policy: &str) -> Result<(), String> {
        self.plan.config.record = Some(plan::RecordPolicy::parse(policy)?);
        Ok(())
    }

    pub(crate) fn trim(&mut self, mode: &str) -> Result<(), String> {
        self.plan.config.trim = mode.parse().map_err(|e: model::Error| e.to_string())?;
        Ok(())
    }

    pub(crate) fn describe(&mut self, text: String) {
        self.plan.description = Some(text);
    }

    pub(crate) fn tunnel_speed(&mut self, v: f64, at: Loc) -> Result<(), String> {
        positive(v, "the tunnel speed (m/s)")?;
        self.plan.config.tunnel_speed_m_s = Some(v);
        self.speed_at = Some(at);
        Ok(())
    }

    pub(crate) fn seed(&mut self, v: f64) -> Result<(), String> {
        self.plan.config.seed = seed_of(v)?;
        Ok(())
    }

    pub(crate) fn record_rate(&mut self, hz: f64) -> Result<(), String> {
        positive(hz, "the recording rate (Hz)")?;
        self.plan.config.record_rate_hz = hz;
        Ok(())
    }

    pub(crate) fn set(&mut self, name: String, value: Value, at: Loc) -> Result<(), String> {
        check_override(&name, &value)?;
        self.set_at.retain(|(n, _)| *n != name);
        self.set_at.push((name.clone(), at));
        self.plan.config.overrides.insert(name, value);
        Ok(())
    }

    /// Declares a script parameter and returns its value in this evaluation: the sweep
    /// point's, or `default`.
    pub(crate) fn param(&mut self, name: String, default: Value, at: Loc) -> Result<Value, String> {
        let ident = name.chars().next().is_some_and(|c| c.is_ascii_lowercase() || c == '_')
            && name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
        if name.len() > MAX_NAME_LEN {
            return Err(format!(
                "a parameter's name has at most {MAX_NAME_LEN} characters, got {}",
                name.len()
            ));
        }
        if !ident || !is_param_name(&name) {
            return Err(format!(
                "a parameter's name is a plain lower-case name like \"gust_hz\" (not {}), got '{name}'",
                SWEEP_CONFIG_KEYS
                    .iter()
                    .chain(["a dotted override"].iter())
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        if matches!(default, Value::Null | Value::Object(_)) {
            return Err(format!("the default of parameter '{name}' must be a number, bool, string or list"));
        }
        if let Some((_, first)) = self.params_at.iter().find(|(n, _)| *n == name) {
            return Err(format!("parameter '{name}' is already declared at {first}"));
        }
        self.params_at.push((name.clone(), at));
        self.param_defaults.insert(name.clone(), default.clone());
        let value = self.bindings.get(&name).cloned().unwrap_or(default);
        self.plan.params.insert(name, value.clone());
        Ok(value)
    }

    // ---- timeline -----------------------------------------------------------------

    /// Advances the clock by `s` seconds (hold and settle).
    pub(crate) fn hold(&mut self, s: f64) -> Result<(), String> {
        non_negative(s, "the time (s)")?;
        self.clock_s = round_ns(self.clock_s + s);
        Ok(())
    }

    /// [`Self::hold`] from the script's call: remembers the call that made the run longer
    /// than the rig's limit (or, until one does, the last), for the duration's message.
    pub(crate) fn hold_at(&mut self, s: f64, at: Loc) -> Result<(), String> {
        self.hold(s)?;
        let past_limit = |t: f64| t > plan::PlanLimits::default().duration_max_s;
        let end_at = &mut self.plan.timeline.end_at;
        if !(past_limit(self.clock_s) && end_at.is_some() && past_limit(self.end_at_s)) {
            *end_at = Some(at);
            self.end_at_s = self.clock_s;
        }
        Ok(())
    }

    fn push(&mut self, action: Action, at: Loc) -> Result<(), String> {
        if self.plan.timeline.events.len() >= self.caps.max_events {
            return Err(format!("the scenario has more than {} events", self.caps.max_events));
        }
        self.plan.timeline.events.push(Event { t_s: self.clock_s, action, at: Some(at) });
        Ok(())
    }

    /// Warns when an angle reads like degrees given as radians: larger than
    /// [`LOOKS_LIKE_DEGREES_RAD`] and not a whole tenth of a degree (what `deg(x)` gives).
    fn check_radians(&mut self, what: &str, rad: f64, at: &Loc) {
        if looks_like_degrees(rad) {
            let d = rad.to_degrees();
            self.warn(
                at,
                format!(
                    "{what} {rad} rad is {d:.2}°: angles are radians; if you meant {rad}°, write deg({rad})"
                ),
            );
        }
    }

    /// Warns when an angle given in radians is more than a third of the rig's limit for it
    /// (`limit_deg`) and not `deg(x)` of a round x: 0.1 meant as 0.1° is 5.7°.
    fn check_angle(&mut self, what: &str, rad: f64, limit_deg: f64, at: &Loc) {
        if rad.abs() > (limit_deg / 3.0).to_radians() && !is_deg_of_round(rad) {
            self.warn(
                at,
                format!(
                    "{what} {rad} rad is {:.2}°, more than a third of the rig's ±{limit_deg}° limit: angles are \
                     radians; if you meant {rad}°, write deg({rad})",
                    rad.to_degrees()
                ),
            );
        }
    }

    /// Warns when a signal's bound lies beyond what the rig lets the signal reach (so the
    /// check can never fail) and reads like degrees or deg/s given as radians.
    fn check_signal_bound(&mut self, signal: Signal, bound: f64, at: &Loc) {
        let (limit, unit) = signal_limit(signal);
        if bound.abs() > limit && !is_deg_of_round(bound) {
            let (shown, per) = if signal == Signal::Q { ("deg/s", "/s") } else { ("°", "") };
            self.warn(
                at,
                format!(
                    "the bound {bound} {unit} on {} is {:.1}{shown}, beyond the rig's ±{:.0}{shown} for it: the check \
                     can never fail; signal bounds are radians{per}, so if you meant {bound}{shown}, write deg({bound})",
                    signal.name(),
                    bound.to_degrees(),
                    limit.to_degrees()
                ),
            );
        }
    }

    pub(crate) fn warn(&mut self, at: &Loc, message: String) {
        if !self.plan.warnings.iter().any(|w| w.message == message) {
            self.plan.warnings.push(plan::Violation { at: Some(at.clone()), message });
        }
    }

    pub(crate) fn pitch_to(&mut self, rad: f64, at: Loc) -> Result<(), String> {
        self.closed_loop_only()?;
        self.check_angle("the pitch reference", rad, plan::PlanLimits::default().theta_ref_max_deg, &at);
        self.theta_ref = rad;
        self.push(Action::PitchRef { theta_ref_rad: rad }, at)
    }

    /// A ramp from the current reference; the clock advances by its duration.
    pub(crate) fn ramp_to(&mut self, rad: f64, s: f64, at: Loc) -> Result<(), String> {
        self.closed_loop_only()?;
        positive(s, "the ramp duration (s)")?;
        self.check_angle("the ramp's end", rad, plan::PlanLimits::default().theta_ref_max_deg, &at);
        let from = self.theta_ref;
        self.push(Action::PitchRamp { from_rad: from, to_rad: rad, duration_s: s }, at.clone())?;
        self.theta_ref = rad;
        self.hold_at(s, at)
    }

    /// The gust generator on (docs/model.md §8); `phase` is the sine's phase φ at switch-on, rad,
    /// within one cycle.
    pub(crate) fn gust_on(
        &mut self,
        freq_hz: f64,
        amplitude: Option<f64>,
        phase: f64,
        at: Loc,
    ) -> Result<(), String> {
        positive(freq_hz, "the gust frequency (Hz)")?;
        finite(phase, "the gust phase (rad)")?;
        if phase.abs() > std::f64::consts::TAU {
            return Err(format!(
                "the gust phase {phase} rad is beyond one cycle (±2π rad, ±360°): angles are radians; if you meant \
                 {phase}°, write deg({phase})"
            ));
        }
        if let Some(a) = amplitude {
            non_negative(a, "the gust amplitude (rad)")?;
            let limit = plan::PlanLimits::default().gust_amplitude_max_deg;
            self.check_angle("the gust amplitude", a, limit, &at);
        }
        self.gust_on = true;
        self.push(Action::GustOn { freq_hz, amplitude_rad: amplitude, phase_rad: phase }, at)
    }

    pub(crate) fn gust_off(&mut self, at: Loc) -> Result<(), String> {
        if !self.gust_on {
            return Err("the gust generator is not on".into());
        }
        self.gust_on = false;
        self.push(Action::GustOff, at)
    }

    pub(crate) fn fin_offset(&mut self, rad: f64, at: Loc) -> Result<(), String> {
        finite(rad, "the fin deflection (rad)")?;
        self.check_angle("the fin deflection", rad, SURFACE_LIMIT_DEG, &at);
        self.push(Action::FinOffset { offset_rad: rad }, at)
    }

    // ---- open loop (characterisation, paper §III-D/E) ------------------------------

    /// No controller in the loop from here on: the surfaces follow `cav_to`, `fin_to`, ….
    pub(crate) fn open_loop(&mut self) -> Result<(), String> {
        if self
            .plan
            .timeline
            .events
            .iter()
            .any(|e| matches!(e.action, Action::PitchRef { .. } | Action::PitchRamp { .. }))
        {
            return Err("open_loop() must come before any pitch reference".into());
        }
        self.plan.timeline.open_loop = true;
        Ok(())
    }

    fn closed_loop_only(&self) -> Result<(), String> {
        if self.plan.timeline.open_loop {
            return Err("the plan is open loop (open_loop()): no controller follows a pitch reference".into());
        }
        Ok(())
    }

    fn open_loop_only(&self) -> Result<(), String> {
        if !self.plan.timeline.open_loop {
            return Err("surface commands need an open-loop plan: call open_loop() first".into());
        }
        Ok(())
    }

    /// The open-loop command of one surface jumps to `rad` (relative to trim).
    pub(crate) fn surface_to(&mut self, surface: SurfaceName, rad: f64, at: Loc) -> Result<(), String> {
        self.open_loop_only()?;
        match surface {
            SurfaceName::Cav => {
                finite(rad, "the cavitator deflection (rad)")?;
                self.check_angle("the cavitator deflection", rad, SURFACE_LIMIT_DEG, &at);
                self.push(Action::CavTo { rad }, at)
            }
            SurfaceName::Fin => self.fin_offset(rad, at),
        }
    }

    /// A sine of `cycles` whole cycles around the surface's level; the clock advances by its length.
    pub(crate) fn surface_sine(
        &mut self,
        surface: SurfaceName,
        amplitude_rad: f64,
        freq_hz: f64,
        cycles: f64,
        at: Loc,
    ) -> Result<(), String> {
        self.open_loop_only()?;
        non_negative(amplitude_rad, "the amplitude (rad)")?;
        self.check_angle("the sine's amplitude", amplitude_rad, SURFACE_LIMIT_DEG, &at);
        positive(freq_hz, "the frequency (Hz)")?;
        positive(cycles, "the number of cycles")?;
        if cycles.fract() != 0.0 {
            return Err(format!("the number of cycles must be whole, got {cycles}"));
        }
        self.push(Action::SurfaceSine { surface, amplitude_rad, freq_hz, cycles }, at.clone())?;
        self.hold_at(cycles / freq_hz, at)
    }

    /// `levels` equal steps of a surface's command from `from` to `to`, each held `hold_s`.
    pub(crate) fn surface_staircase(
        &mut self,
        surface: SurfaceName,
        from: f64,
        to: f64,
        levels: f64,
        hold_s: f64,
        at: Loc,
    ) -> Result<(), String> {
        self.open_loop_only()?;
        positive(hold_s, "the hold time (s)")?;
        if !(levels.fract() == 0.0 && levels >= 2.0) {
            return Err(format!("a staircase needs a whole number of levels >= 2, got {levels}"));
        }
        let n = levels as usize;
        for i in 0..n {
            let x = from + (to - from) * i as f64 / (n - 1) as f64;
            self.surface_to(surface, x, at.clone())?;
            self.hold_at(hold_s, at.clone())?;
        }
        Ok(())
    }

    pub(crate) fn segment(&mut self, label: String, at: Loc) -> Result<(), String> {
        let label = non_empty(label, "the segment label")?;
        if label.chars().count() > MAX_NAME_LEN {
            return Err(format!(
                "a segment label has at most {MAX_NAME_LEN} characters, got {}",
                label.chars().count()
            ));
        }
        if let Some((_, first)) = self.segment_at.iter().find(|(l, _)| *l == label) {
            return Err(format!("segment '{label}' was already started at {first}"));
        }
        self.segment_at.push((label.clone(), at.clone()));
        self.push(Action::Segment { label }, at)
    }

    // ---- expectations -------------------------------------------------------------

    pub(crate) fn expect(
        &mut self,
        scope: Option<String>,
        metric: String,
        comparison: Comparison,
        at: Loc,
    ) -> Result<(), String> {
        self.expect_scoped(scope.map_or(Scope::Run, Scope::Segment), metric, comparison, at)
    }

    /// A check of one metric in `scope` (a report when `comparison` is `Report`).
    pub(crate) fn expect_scoped(
        &mut self,
        scope: Scope,
        metric: String,
        comparison: Comparison,
        at: Loc,
    ) -> Result<(), String> {
        let Some(info) = metric_info(&metric) else {
            let names: Vec<&str> = plan::METRIC_NAMES.iter().map(|m| m.name).collect();
            let hint = crate::suggest::did_you_mean(&metric, &names)
                .map_or(String::new(), |s| format!("did you mean '{s}'? "));
            return Err(format!("unknown metric '{metric}' ({hint}known: {})", metric_name_list()));
        };
        // A bound that is deg(x) of a round x is a degree bound converted twice.
        let bounds = match comparison {
            Comparison::Lt { bound }
            | Comparison::Le { bound }
            | Comparison::Gt { bound }
            | Comparison::Ge { bound } => {
                vec![bound]
            }
            Comparison::Near { value, tolerance } => match tolerance {
                plan::Tolerance::Abs(t) => vec![value, t],
                plan::Tolerance::Pct(_) => vec![value],
            },
            Comparison::Report => Vec::new(),
        };
        if let Scope::Step(_) = scope
            && !info.per_step
        {
            let per_step: Vec<&str> =
                plan::METRIC_NAMES.iter().filter(|m| m.per_step).map(|m| m.name).collect();
            return Err(format!(
                "{metric} is not a per-step metric: a step's check takes one of {}",
                per_step.join(", ")
            ));
        }
        if let Some(bound) = bound_of(&comparison) {
            check_metric_bound(info, &comparison, bound)?;
            if let Some(message) = fraction_for_percent(info, bound) {
                self.warn(&at, message);
            }
        }
        if info.unit.starts_with("deg") && bounds.iter().any(|b| is_deg_of_round(*b)) {
            self.warn(
                &at,
                format!(
                    "{metric} is in {} already: the bound looks like deg(…) of a round number; write the degrees",
                    info.unit
                ),
            );
        }
        self.plan.expectations.push(Expectation { metric, comparison, scope, at: Some(at) });
        Ok(())
    }

    /// The step index a script wrote (`expect_step(i, …)`): a whole number >= 0.
    pub(crate) fn point_index(i: f64) -> Result<usize, String> {
        if i.is_finite() && i >= 0.0 && i.fract() == 0.0 && i < 1e9 {
            Ok(i as usize)
        } else {
            Err(format!("a point index must be a whole number >= 0 (the first point is 0), got {i}"))
        }
    }

    pub(crate) fn step_index(i: f64) -> Result<usize, String> {
        if i.is_finite() && i >= 0.0 && i.fract() == 0.0 && i < 1e9 {
            Ok(i as usize)
        } else {
            Err(format!("the step index must be a whole number >= 0 (the first step is 0), got {i}"))
        }
    }

    /// The settling band of every step's settling metrics: `pct` percent of the step and/or
    /// `abs_rad` (the larger of the two applies; one absent is off).
    pub(crate) fn settling_band(
        &mut self,
        pct: Option<f64>,
        abs_rad: Option<f64>,
        at: Loc,
    ) -> Result<(), String> {
        if let Some(first) = &self.settling_at {
            return Err(format!("the settling band is already set at {first}: give it once"));
        }
        if pct.is_none() && abs_rad.is_none() {
            return Err("the settling band needs pct, abs or both, like #{ pct: 5.0, abs: deg(0.2) }".into());
        }
        if let Some(p) = pct
            && !(p.is_finite() && p > 0.0 && p < 100.0)
        {
            return Err(format!(
                "the settling band's pct must be > 0 and < 100 (percent of the step), got {p}"
            ));
        }
        if let Some(p) = pct
            && p < 1.0
        {
            self.warn(
                &at,
                format!(
                    "the settling band's pct is in percent: {p} is {p} % of the step; if you meant {} %, write pct: {}",
                    p * 100.0,
                    p * 100.0
                ),
            );
        }
        if let Some(a) = abs_rad {
            positive(a, "the settling band's abs (rad)")?;
            self.check_radians("the settling band's abs", a, &at);
        }
        let band = plan::SettlingBand { pct: pct.unwrap_or(0.0), abs_rad: abs_rad.unwrap_or(0.0) };
        self.plan.timeline.settling = Some(band);
        self.settling_at = Some(at);
        Ok(())
    }

    /// Tightens or, with a reason, relaxes the envelope (plan::Envelope); once a plan. What it
    /// relaxes is judged against the plan's vehicle once the plan is complete (plan::violations).
    pub(crate) fn envelope(&mut self, change: plan::EnvelopeChange) -> Result<(), String> {
        if let Some(first) = self.plan.timeline.envelope.as_ref().and_then(|c| c.at.as_ref()) {
            return Err(format!("the envelope is already set at {first}: give it once"));
        }
        plan::Envelope::validate(&change).map_err(|e| e.to_string())?;
        self.plan.timeline.envelope = Some(change);
        Ok(())
    }

    /// A check of the whole campaign (a sweep or Monte Carlo), judged on its statistics.
    pub(crate) fn expect_campaign(&mut self, judge: plan::CampaignJudge, at: Loc) -> Result<(), String> {
        match &judge {
            plan::CampaignJudge::Metric { metric, stat, comparison } => {
                let Some(info) = metric_info(metric) else {
                    let names: Vec<&str> = plan::METRIC_NAMES.iter().map(|m| m.name).collect();
                    let hint = crate::suggest::did_you_mean(metric, &names)
                        .map_or(String::new(), |s| format!("did you mean '{s}'? "));
                    return Err(format!("unknown metric '{metric}' ({hint}known: {})", metric_name_list()));
                };
                // A statistic of the runs' values lies in the metric's range (a spread is >= 0 anyway).
                if let Some(bound) = bound_of(comparison)
                    && *stat != plan::CampaignStat::Std
                {
                    check_metric_bound(info, comparison, bound)?;
                    if let Some(message) = fraction_for_percent(info, bound) {
                        self.warn(&at, message);
                    }
                }
            }
            plan::CampaignJudge::Trend { metric, .. } | plan::CampaignJudge::VsPoint { metric, .. } => {
                if metric_info(metric).is_none() {
                    let names: Vec<&str> = plan::METRIC_NAMES.iter().map(|m| m.name).collect();
                    let hint = crate::suggest::did_you_mean(metric, &names)
                        .map_or(String::new(), |s| format!("did you mean '{s}'? "));
                    return Err(format!("unknown metric '{metric}' ({hint}known: {})", metric_name_list()));
                }
                if let plan::CampaignJudge::VsPoint { op, point, reference, .. } = &judge {
                    if !plan::COMPARISON_OPS.contains(&op.name()) {
                        return Err(format!(
                            "two points compare with one of {}, not '{}'",
                            plan::COMPARISON_OPS.join(", "),
                            op.name()
                        ));
                    }
                    if *point == Some(*reference) {
                        return Err(format!("point #{reference} compared with itself: name two points"));
                    }
                }
            }
            plan::CampaignJudge::PassFraction { fraction, confidence } => {
                if !(*fraction > 0.0 && *fraction <= 1.0) {
                    return Err(format!(
                        "the pass fraction must be > 0 and <= 1 (0.9 is 90%), got {fraction}"
                    ));
                }
                if !(*confidence > 0.5 && *confidence < 1.0) {
                    return Err(format!(
                        "the confidence must be > 0.5 and < 1 (0.95 is 95%), got {confidence}"
                    ));
                }
            }
        }
        self.campaign_at.push(at.clone());
        self.plan.campaign.push(plan::CampaignExpectation { judge, at: Some(at) });
        Ok(())
    }

    /// A `Near` comparison; `unit` is "" (absolute) or "%".
    pub(crate) fn near(value: f64, tol: f64, unit: &str) -> Result<Comparison, String> {
        non_negative(tol, "the tolerance")?;
        let tolerance = match unit {
            "" | "abs" => Tolerance::Abs(tol),
            "%" | "pct" => Tolerance::Pct(tol),
            other => return Err(format!("the tolerance unit must be \"%\" or \"abs\", got \"{other}\"")),
        };
        Ok(Comparison::Near { value, tolerance })
    }

    pub(crate) fn assert(
        &mut self,
        signal: &str,
        op: &str,
        value: f64,
        window: Window,
        at: Loc,
    ) -> Result<(), String> {
        let signal = Signal::parse(signal)?;
        let op = BoundOp::parse(op)?;
        match &window {
            Window::Between { from_s, to_s } => {
                non_negative(*from_s, "the window start (s)")?;
                if to_s <= from_s {
                    return Err(format!("the window ends ({to_s} s) before it starts ({from_s} s)"));
                }
            }
            Window::Segment { after_s, .. } => {
                non_negative(*after_s, "the delay after the segment start (s)")?
            }
            Window::EachStep { after_s, for_s } => {
                non_negative(*after_s, "the delay after each step (s)")?;
                if let Some(d) = for_s {
                    positive(*d, "the window length (s)")?;
                }
            }
            Window::Run => {}
        }
        if matches!(op, BoundOp::Lt | BoundOp::Le | BoundOp::AbsLt | BoundOp::AbsLe) {
            self.check_signal_bound(signal, value, &at);
        }
        self.plan.assertions.push(Assertion {
            signal,
            bound: SignalBound { op, value },
            window,
            at: Some(at),
        });
        Ok(())
    }

    // ---- sweeps -------------------------------------------------------------------

    pub(crate) fn sweep(&mut self, name: String, values: Vec<Value>, at: Loc) -> Result<(), String> {
        if values.is_empty() {
            return Err(format!("the sweep of '{name}' has no values"));
        }
        for v in &values {
            match name.as_str() {
                "seed" => {
                    seed_of(v.as_f64().ok_or("seed values must be integers")?)?;
                    if !v.is_u64() {
                        return Err(format!("seed values must be integers >= 0, got {v}"));
                    }
                }
                "tunnel_speed" => {
                    positive(
                        v.as_f64().ok_or("tunnel_speed values must be numbers")?,
                        "the tunnel speed (m/s)",
                    )?;
                }
                // A parameter: checked against the declarations in `finish` (a script may
                // declare it after sweeping it).
                n if is_param_name(n) => {
                    if matches!(v, Value::Null | Value::Object(_)) {
                        return Err(format!(
                            "values of parameter '{name}' must be numbers, bools, strings or lists"
                        ));
                    }
                }
                _ => check_override(&name, v)?,
            }
        }
        self.check_not_swept(&name)?;
        let points = self.point_count().saturating_mul(values.len());
        if points > self.caps.max_sweep_points {
            return Err(format!(
                "the sweep would have {points} points, more than {}",
                self.caps.max_sweep_points
            ));
        }
        self.axes.push((SweepAxis { name, values }, at));
        Ok(())
    }

    /// Warns on `settles_within` tolerances that read like degrees, or that are not
    /// smaller than a step they judge (such a check always holds).
    fn tolerance_warnings(&mut self) {
        let mut found: Vec<(Loc, String)> = Vec::new();
        let smallest = self
            .plan
            .timeline
            .steps
            .iter()
            .map(|s| ((s.to_rad - s.from_rad).abs(), s.t_s))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        for a in &self.plan.assertions {
            let (Window::EachStep { .. }, Signal::ThetaErr, Some(at)) = (&a.window, a.signal, &a.at) else {
                continue;
            };
            let tol = a.bound.value;
            if looks_like_degrees(tol) {
                found.push((
                    at.clone(),
                    format!("the tolerance {tol} rad is {:.2}°: tolerances are radians; write deg({tol}) for {tol}°", tol.to_degrees()),
                ));
            } else if let Some((step, t)) = smallest.filter(|(s, _)| tol >= *s) {
                found.push((
                    at.clone(),
                    format!(
                        "the tolerance {:.3}° is not smaller than the {:.3}° step at {t} s: the check always holds there",
                        tol.to_degrees(),
                        step.to_degrees()
                    ),
                ));
            }
        }
        for (at, m) in found {
            self.warn(&at, m);
        }
    }

    /// Points of the sweep so far.
    fn point_count(&self) -> usize {
        let axes = self.axes.iter().fold(1usize, |n, (a, _)| n.saturating_mul(a.values.len()));
        let tables = self.tables.iter().fold(axes, |n, (t, _)| n.saturating_mul(t.rows.len()));
        self.monte_carlo.as_ref().map_or(tables, |(k, _, _)| tables.saturating_mul(*k))
    }

    fn check_not_swept(&self, name: &str) -> Result<(), String> {
        let axis = self.axes.iter().find(|(a, _)| a.name == name).map(|(_, at)| at);
        let table = self.tables.iter().find(|(t, _)| t.names.iter().any(|n| n == name)).map(|(_, at)| at);
        let mc = self
            .monte_carlo
            .as_ref()
            .filter(|(_, d, _)| d.iter().any(|(n, _)| n == name))
            .map(|(_, _, at)| at);
        match axis.or(table).or(mc) {
            Some(first) => Err(format!("'{name}' is already swept at {first}")),
            None => Ok(()),
        }
    }

    /// A paired sweep: the i-th values of every list make point i (the lists are as long
    /// as each other); it multiplies with the other sweeps like one axis.
    pub(crate) fn sweep_zip(&mut self, lists: Vec<(String, Vec<Value>)>, at: Loc) -> Result<(), String> {
        let Some(len) = lists.first().map(|(_, v)| v.len()) else {
            return Err("the paired sweep is empty".into());
        };
        if let Some((n, v)) = lists.iter().find(|(_, v)| v.len() != len) {
            let first = &lists[0].0;
            return Err(format!(
                "'{n}' has {} values but '{first}' has {len}: paired lists are as long as each other",
                v.len()
            ));
        }
        let points = self.point_count().saturating_mul(len);
        if points > self.caps.max_sweep_points {
            return Err(format!(
                "the sweep would have {points} points, more than {}",
                self.caps.max_sweep_points
            ));
        }
        // The same checks as one axis each, on a throw-away copy.
        let mut probe = PlanBuilder::new("probe", self.caps);
        for (n, v) in &lists {
            self.check_not_swept(n)?;
            probe.sweep(n.clone(), v.clone(), at.clone())?;
        }
        let names: Vec<String> = lists.iter().map(|(n, _)| n.clone()).collect();
        let rows = (0..len).map(|i| lists.iter().map(|(_, v)| v[i].clone()).collect()).collect();
        self.tables.push((SweepTable { kind: TableKind::Zip, names, rows, sources: Vec::new() }, at));
        Ok(())
    }

    /// Monte Carlo: `n` samples of the named settings, drawn in `finish` from the plan's
    /// seed; each sample also gets a seed of its own.
    pub(crate) fn monte_carlo(&mut self, n: f64, dists: Vec<(String, Dist)>, at: Loc) -> Result<(), String> {
        if let Some((_, _, first)) = &self.monte_carlo {
            return Err(format!(
                "monte_carlo is already called at {first}: give all its settings in one map"
            ));
        }
        if !(n.fract() == 0.0 && n >= 1.0) {
            return Err(format!("the number of samples must be a whole number >= 1, got {n}"));
        }
        let n = n as usize;
        if dists.is_empty() {
            return Err(
                "monte_carlo needs at least one setting to draw, like #{ \"vehicle.iyy\": normal_rel(0.05) }"
                    .into(),
            );
        }
        let points = self.point_count().saturating_mul(n);
        if points > self.caps.max_sweep_points {
            return Err(format!(
                "the sweep would have {points} points, more than {}",
                self.caps.max_sweep_points
            ));
        }
        for (name, d) in &dists {
            self.check_not_swept(name)?;
            crate::montecarlo::check_draw(name, d)?;
        }
        self.check_not_swept("seed")?;
        self.monte_carlo = Some((n, dists, at));
        Ok(())
    }

    // ---- the end ------------------------------------------------------------------

    /// The finished plan, or the first problem found in it (in script order).
    pub(crate) fn finish(mut self) -> Result<(Plan, Vec<String>), Failure> {
        if self.clock_s <= 0.0 {
            return Err((
                None,
                "the scenario lasts 0 s: give it a duration with hold(seconds) or settle(seconds)".into(),
            ));
        }
        let tl = &mut self.plan.timeline;
        tl.duration_s = self.clock_s;
        tl.derive();
        let mut problems: Vec<Failure> = Vec::new();
        for e in &tl.events {
            let call = match e.action {
                Action::PitchRef { .. } => "pitch_to",
                Action::GustOn { .. } => "gust_on",
                Action::FinOffset { .. } => "fin_offset",
                Action::CavTo { .. } => "cav_to",
                // A segment with no time has its own message; gust_off at the end is tidy.
                _ => continue,
            };
            if e.t_s >= tl.duration_s - plan::TIME_EPS_S {
                problems.push((
                    e.at.clone(),
                    format!(
                        "{call} at {:.3} s comes after the last hold: the run ends there, so it would never act; \
                         hold after it (like hold(2.0)) or remove it",
                        e.t_s
                    ),
                ));
            }
        }
        for seg in &tl.segments {
            if seg.end_s - seg.start_s <= plan::TIME_EPS_S {
                let at = self.segment_at.iter().find(|(l, _)| *l == seg.label).map(|(_, a)| a.clone());
                problems.push((
                    at,
                    format!("segment '{}' has no time in it (hold after starting it)", seg.label),
                ));
            }
        }
        if self.gust_on {
            let at =
                self.plan.timeline.events.iter().rev().find(|e| matches!(e.action, Action::GustOn { .. }));
            let at = at.and_then(|e| e.at.clone()).unwrap_or(Loc { line: 0, column: 0, module: None });
            self.warn(&at, "the gust is still on at the end of the run: end it with gust_off()".into());
        }
        self.tolerance_warnings();
        let tl = &self.plan.timeline;
        let known: Vec<&str> = tl.segments.iter().map(|s| s.label.as_str()).collect();
        let unknown = |label: &str| {
            let list = if known.is_empty() { "none".to_string() } else { known.join("', '") };
            let hint = crate::suggest::did_you_mean(label, &known)
                .map_or(String::new(), |s| format!(" did you mean '{s}'?"));
            format!("unknown segment '{label}' (the scenario has: '{list}'){hint}")
        };
        for x in &self.plan.expectations {
            if let Scope::Segment(label) = &x.scope
                && !known.contains(&label.as_str())
            {
                problems.push((x.at.clone(), unknown(label)));
            }
        }
        for x in &self.plan.expectations {
            if let Scope::Step(i) = x.scope
                && i >= tl.steps.len()
            {
                let have = match tl.steps.len() {
                    0 => "the run has no pitch step".to_string(),
                    1 => "the run has 1 pitch step (index 0)".to_string(),
                    n => format!("the run has {n} pitch steps (0 to {})", n - 1),
                };
                problems.push((x.at.clone(), format!("step index {i} is out of range: {have}")));
            }
        }
        for a in &self.plan.assertions {
            if let Window::Segment { label, .. } = &a.window
                && !known.contains(&label.as_str())
            {
                problems.push((a.at.clone(), unknown(label)));
            }
        }
        for (axis, at) in &self.axes {
            if let Some((_, set_at)) = self.set_at.iter().find(|(n, _)| *n == axis.name) {
                problems
                    .push((Some(at.clone()), format!("'{}' is both set (at {set_at}) and swept", axis.name)));
            }
        }
        let speed_set = self.set_at.iter().find(|(n, _)| n == "vehicle.speed").map(|(_, a)| a.clone());
        let speed_swept = self.axes.iter().find(|(a, _)| a.name == "vehicle.speed").map(|(_, a)| a.clone());
        let speed_axis = self.axes.iter().find(|(a, _)| a.name == "tunnel_speed").map(|(_, a)| a.clone());
        let tunnel = self.speed_at.clone().or(speed_axis);
        if let (Some(t), Some(v)) = (tunnel, speed_set.or(speed_swept)) {
            problems.push((
                Some(v),
                format!("vehicle.speed conflicts with the tunnel speed given at {t}; use one"),
            ));
        }
        let swept = self
            .axes
            .iter()
            .map(|(a, at)| (&a.name, at))
            .chain(self.tables.iter().flat_map(|(t, at)| t.names.iter().map(move |n| (n, at))));
        let mc_names = self.monte_carlo.iter().flat_map(|(_, d, at)| d.iter().map(move |(n, _)| (n, at)));
        for (name, at) in swept.chain(mc_names) {
            if is_param_name(name) && !self.params_at.iter().any(|(p, _)| p == name) {
                let declared: Vec<&str> = self.params_at.iter().map(|(p, _)| p.as_str()).collect();
                let hint = crate::suggest::did_you_mean(name, &declared)
                    .map_or(String::new(), |s| format!(" (did you mean '{s}'?)"));
                problems.push((
                    Some(at.clone()),
                    format!(
                        "'{name}' is neither a parameter of the script{hint} nor a setting: declare it with \
                         param(\"{name}\", default), or sweep a dotted override (vehicle.…, controller.…, \
                         backend.…) or one of: {}",
                        SWEEP_CONFIG_KEYS.join(", ")
                    ),
                ));
            }
        }
        let mut tables: Vec<SweepTable> = self.tables.iter().map(|(t, _)| t.clone()).collect();
        if let Some((n, dists, at)) = &self.monte_carlo {
            match sample_table(*n, dists, self.plan.config.seed, &self.param_defaults) {
                Ok(t) => tables.push(t),
                Err(e) => problems.push((Some(at.clone()), e)),
            }
        }
        if self.axes.is_empty() && tables.is_empty() {
            for at in &self.campaign_at {
                problems.push((
                    Some(at.clone()),
                    "a campaign check needs a campaign: add a sweep or monte_carlo(n, …) (one run has no statistics)"
                        .into(),
                ));
            }
        }
        if !self.axes.is_empty() || !tables.is_empty() {
            let axes: Vec<SweepAxis> = self.axes.iter().map(|(a, _)| a.clone()).collect();
            let first = self.axes.first().map(|(_, at)| at).or(self.tables.first().map(|(_, at)| at));
            let first = first.or(self.monte_carlo.as_ref().map(|(_, _, at)| at)).cloned();
            match Sweep::product(axes, tables, self.caps.max_sweep_points) {
                Ok(s) => {
                    problems.extend(point_check_problems(&self.plan.campaign, &s));
                    self.plan.sweep = Some(s);
                }
                Err(e) => problems.push((first, e.to_string())),
            }
        }
        problems.extend(self.changed_setting());
        problems.sort_by_key(|(at, _)| at.as_ref().map(|l| (l.module.is_some(), l.line, l.column)));
        match problems.into_iter().next() {
            Some(p) => Err(p),
            None => Ok((self.plan, self.log)),
        }
    }
}

/// Refuses a bound no value of the metric can meet (or that every value meets): one outside
/// the metric's range, or at its edge with a strict comparison.
fn check_metric_bound(info: &plan::MetricInfo, c: &Comparison, bound: f64) -> Result<(), String> {
    let (lo, hi) = info.range();
    let unit = format!(" {}", info.unit);
    let never = match c {
        Comparison::Lt { .. } => bound <= lo,
        Comparison::Le { .. } | Comparison::Near { .. } => bound < lo,
        Comparison::Gt { .. } => bound >= hi,
        Comparison::Ge { .. } => bound > hi,
        Comparison::Report => false,
    };
    let always = match c {
        Comparison::Lt { .. } | Comparison::Le { .. } => bound > hi,
        Comparison::Gt { .. } | Comparison::Ge { .. } => bound < lo,
        Comparison::Near { .. } => bound > hi,
        Comparison::Report => false,
    };
    if !(never || always) {
        return Ok(());
    }
    let range = match (lo.is_finite(), hi.is_finite()) {
        (true, false) => format!("at least {lo}{unit}"),
        (false, true) => format!("at most {hi}{unit}"),
        _ => format!("between {lo}{unit} and {hi}{unit}"),
    };
    let (name, verdict) = (info.name, if never { "can never pass" } else { "always passes" });
    Err(format!("{name} {c}{unit} {verdict}: {name} is {range}; the bound {bound} is outside what it can be"))
}

/// The number a comparison compares with (a near bound's expected value).
fn bound_of(c: &Comparison) -> Option<f64> {
    match *c {
        Comparison::Lt { bound }
        | Comparison::Le { bound }
        | Comparison::Gt { bound }
        | Comparison::Ge { bound } => Some(bound),
        Comparison::Near { value, .. } => Some(value),
        Comparison::Report => None,
    }
}

/// A warning when a percentage bound reads like a fraction (0.2 for 20 %).
fn fraction_for_percent(info: &plan::MetricInfo, bound: f64) -> Option<String> {
    (info.unit == "%" && bound > 0.0 && bound < 1.0).then(|| {
        format!(
            "{} is in percent: a bound of {bound} is {bound} %, not {} %; if you meant {} %, write {}",
            info.name,
            bound * 100.0,
            bound * 100.0,
            bound * 100.0
        )
    })
}

/// Longest segment label or parameter name: names to read in a table, not data.
const MAX_NAME_LEN: usize = 100;

/// The point-comparing campaign checks against the sweep they compare: a trend is along a
/// swept name with numbers for values, and a compared point exists.
fn point_check_problems(checks: &[plan::CampaignExpectation], sweep: &Sweep) -> Vec<Failure> {
    let mut out = Vec::new();
    let n = sweep.points.len();
    for c in checks {
        match &c.judge {
            plan::CampaignJudge::Trend { along, .. } => {
                let values: Vec<&Value> = sweep.points.iter().filter_map(|p| p.values.get(along)).collect();
                let swept: Vec<&str> = sweep
                    .points
                    .first()
                    .map_or(Vec::new(), |p| p.values.keys().map(String::as_str).collect());
                if values.len() != n {
                    out.push((
                        c.at.clone(),
                        format!(
                            "a trend along '{along}', which the sweep does not vary (it sweeps: {})",
                            swept.join(", ")
                        ),
                    ));
                } else if values.iter().any(|v| !v.is_number()) {
                    out.push((c.at.clone(), format!("a trend along '{along}' needs numbers for its values")));
                }
            }
            plan::CampaignJudge::VsPoint { point, reference, .. } => {
                for i in point.iter().chain(std::iter::once(reference)) {
                    if *i >= n {
                        out.push((
                            c.at.clone(),
                            format!(
                                "point #{i} is out of range: the campaign has {n} points (0 to {})",
                                n.saturating_sub(1)
                            ),
                        ));
                    }
                }
            }
            _ => {}
        }
    }
    out
}

/// The tunnel-scale vehicles' surface deflection limit, degrees.
const SURFACE_LIMIT_DEG: f64 = 10.0;

/// How far the rig lets a signal go, in its unit (rad or rad/s), and that unit: the pitch
/// limit for θ (twice for the error), the surface limit for deflections, and for q the
/// fastest pitch motion the limits allow: the largest gust frequency at the pitch limit.
fn signal_limit(signal: Signal) -> (f64, &'static str) {
    let l = plan::PlanLimits::default();
    let theta = l.theta_ref_max_deg.to_radians();
    match signal {
        Signal::Theta => (theta, "rad"),
        Signal::ThetaErr => (2.0 * theta, "rad"),
        Signal::Q => (2.0 * std::f64::consts::PI * l.gust_freq_max_hz * theta, "rad/s"),
        Signal::Cav | Signal::CavCmd | Signal::Fin => (SURFACE_LIMIT_DEG.to_radians(), "rad"),
    }
}

/// Above this a pitch or tolerance in radians (about 9.7°) is unusual for a tunnel-scale test.
const LOOKS_LIKE_DEGREES_RAD: f64 = 0.17;

/// Whether `rad` is larger than a tunnel-scale angle and not what `deg(x)` of a whole tenth
/// of a degree gives.
fn looks_like_degrees(rad: f64) -> bool {
    rad.abs() > LOOKS_LIKE_DEGREES_RAD && !is_deg_of_round(rad)
}

/// Whether `x` is `deg(d)` of a d that is a whole tenth (and `x` itself is not round).
fn is_deg_of_round(x: f64) -> bool {
    let d = x.to_degrees() * 10.0;
    let round = |v: f64| (v - v.round()).abs() < 1e-6;
    x != 0.0 && round(d) && !round(x * 10.0)
}

fn non_empty(s: String, what: &str) -> Result<String, String> {
    if s.trim().is_empty() { Err(format!("{what} must not be empty")) } else { Ok(s) }
}

fn positive(x: f64, what: &str) -> Result<(), String> {
    if x.is_finite() && x > 0.0 { Ok(()) } else { Err(format!("{what} must be > 0, got {x}")) }
}

fn finite(x: f64, what: &str) -> Result<(), String> {
    if x.is_finite() { Ok(()) } else { Err(format!("{what} must be a finite number, got {x}")) }
}

fn non_negative(x: f64, what: &str) -> Result<(), String> {
    if x.is_finite() && x >= 0.0 { Ok(()) } else { Err(format!("{what} must be >= 0, got {x}")) }
}

fn seed_of(v: f64) -> Result<u64, String> {
    if v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v < 2f64.powi(63) {
        Ok(v as u64)
    } else {
        Err(format!("the seed must be a whole number >= 0, got {v}"))
    }
}
