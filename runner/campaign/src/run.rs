//! One run, start to finish: trim and linearise the vehicle, fly the nonlinear
//! prediction, fly the chosen backend through the same schedule, and compute the
//! metrics of docs/model.md §12 against the prediction.

use model::analysis::{LoopSetup, analyze_loop};
use model::controller::Controller;
use model::linearize::linearize;
use model::trim::{Trim, TrimMode, trim};
use model::vehicle::{Vehicle, VehicleConfig};
use model::{Error, Result};
use nalgebra::{Matrix4, Matrix4x2};
use plan::{Backend, Plan, Timeline, apply_overrides};
use sim::engine::{LoopConfig, LoopStats, Sample, StopFlag, Telemetry, fly, sample_count};
use sim::metrics::{MetricSettings, Metrics, compute};
use sim::plant::{HybridPlant, NonlinearPlant};
use sim::transducer::{Mount, sim::SimConfig, sim::SimTransducer};
use std::sync::Arc;

/// Everything a run needs, resolved and validated: no names left to look up.
#[derive(Clone, Debug)]
pub struct RunSpec {
    pub vehicle: Vehicle,
    pub controller: Controller,
    pub sim: SimConfig,
    pub backend: Backend,
    pub trim_mode: TrimMode,
    pub seed: u64,
    pub record_rate_hz: f64,
    pub timeline: Timeline,
    /// Raised by another thread to stop the run early.
    pub stop: Option<StopFlag>,
    /// Pace the loop to wall-clock time (always on for the rig).
    pub realtime: bool,
    /// The rig to use when `backend` is `rig` (None: a rig run fails with "no rig configured").
    pub rig: Option<rig::RigConfig>,
}

/// What a run needs that its seed does not change: the trim point, the linear model, its
/// discretisation at the loop step and the nonlinear prediction (docs/model.md §4, §5, §7).
/// Computed once per [`RunSpec::prepared_key`] and shared by every run with that key.
#[derive(Clone, Debug)]
pub struct Prepared {
    pub trim: Trim,
    pub linear: model::linearize::LinearModel,
    /// Φ and Γ of the zero-order-hold model over A and B_F at the loop step.
    pub discrete: (Matrix4<f64>, Matrix4x2<f64>),
    pub prediction: Arc<Vec<Sample>>,
    /// The predicted loop's figures as metrics (`predicted_*`, docs/model.md §10): the same for
    /// every seed of a configuration, so computed once with the rest.
    pub loop_figures: Vec<(&'static str, f64)>,
}

/// What a run produced: the recorded trace, the prediction at the same times, metrics.
#[derive(Clone, Debug)]
pub struct RunOutcome {
    pub trace: Vec<Sample>,
    pub prediction: Arc<Vec<Sample>>,
    pub metrics: Metrics,
    pub stats: LoopStats,
}

/// Duplicates every sample into two sinks (e.g. the metrics trace and the recorder).
pub struct Tee<'a, A, B>(pub &'a mut A, pub &'a mut B);

impl<A: Telemetry, B: Telemetry> Telemetry for Tee<'_, A, B> {
    fn sample(&mut self, s: &Sample) {
        self.0.sample(s);
        self.1.sample(s);
    }
    fn event(&mut self, t: f64, text: &str) {
        self.0.event(t, text);
        self.1.event(t, text);
    }
    fn log(&mut self, t: f64, level: sim::engine::Level, text: &str) {
        self.0.log(t, level, text);
        self.1.log(t, level, text);
    }
    fn abort(&mut self, t: f64, reason: &str) {
        self.0.abort(t, reason);
        self.1.abort(t, reason);
    }
    fn timing(&mut self, t: f64, timing: &sim::pacer::LoopTiming) {
        self.0.timing(t, timing);
        self.1.timing(t, timing);
    }
    fn start(&mut self, start_unix_ns: u64) {
        self.0.start(start_unix_ns);
        self.1.start(start_unix_ns);
    }
    fn prediction(&mut self, prediction: &[Sample]) {
        self.0.prediction(prediction);
        self.1.prediction(prediction);
    }
}

/// A sink that drops everything (no recorder).
pub struct Discard;

impl Telemetry for Discard {
    fn sample(&mut self, _: &Sample) {}
}

impl RunSpec {
    /// Resolves one point of a plan (no sweep left): loads the vehicle and controller,
    /// applies the `vehicle.*`, `controller.*` and `backend.*` overrides, validates all.
    pub fn from_plan(plan: &Plan) -> Result<Self> {
        let c = &plan.config;
        Self::from_parts(plan, &VehicleConfig::load(&c.vehicle)?, Controller::load(&c.controller)?)
    }

    /// As [`RunSpec::from_plan`] with the plan's vehicle and controller files already read
    /// (`vehicle` before the plan's overrides): runs of one plan read them once.
    pub fn from_parts(plan: &Plan, vehicle: &VehicleConfig, mut controller: Controller) -> Result<Self> {
        let c = &plan.config;
        let vehicle = c.apply_vehicle(vehicle)?.build()?;
        for (key, value) in c.overrides_for("controller.") {
            let scale = plan::scale_of(&value);
            let v = scale.or(value.as_f64()).filter(|v| v.is_finite()).ok_or_else(|| {
                Error::Config(format!("controller.{key} must be a finite number, got {value}"))
            })?;
            match key.as_str() {
                "outer_kp" => controller.outer_kp = scale.map_or(v, |s| controller.outer_kp * s),
                // A factor on K_q(z) (its C and D), nominal 1: the whole loop's gain, which
                // is what a gain margin measures (docs/model.md §10).
                "inner_gain" => {
                    if v <= 0.0 {
                        return Err(Error::Config(format!(
                            "controller.inner_gain must be > 0 (a factor on the inner controller, nominal 1), got {v}"
                        )));
                    }
                    controller.inner.c *= v;
                    controller.inner.d *= v;
                }
                _ => {
                    return Err(Error::Config(format!(
                        "controller.{key} cannot be overridden (only {} can)",
                        plan::CONTROLLER_KEYS
                            .iter()
                            .map(|k| format!("controller.{k}"))
                            .collect::<Vec<_>>()
                            .join(" and ")
                    )));
                }
            }
        }
        // The vehicle file's identified servo and gust amplitude replace the defaults; the
        // scenario's `backend.*` overrides still win.
        let sim: SimConfig =
            apply_overrides(&SimConfig::for_vehicle(&vehicle.config), "backend.", &c.overrides)?;
        sim.validate()?;
        Ok(Self {
            vehicle,
            controller,
            sim,
            backend: c.backend,
            trim_mode: c.trim,
            seed: c.seed,
            record_rate_hz: c.record_rate_hz,
            timeline: plan.timeline.clone(),
            stop: None,
            realtime: false,
            rig: None,
        })
    }

    /// Everything the run checks before and as its loop starts, without flying it: the
    /// trim, the linear model and its modes, the plant's and the servos' discretisation, the
    /// backend, and the loop timing. What a submission runs so a run never fails on a value
    /// it was given.
    pub fn preflight(&self) -> Result<()> {
        let t = trim(&self.vehicle, self.trim_mode)?;
        let lin = linearize(&self.vehicle, &t);
        lin.modes()?;
        let cfg = self.loop_config();
        sample_count(&self.timeline, &cfg)?;
        sim::engine::whole_steps(self.controller.sample_time_s, cfg.step_s, "the controller sample time")?;
        NonlinearPlant::new(&self.vehicle, &t, &self.sim)?;
        if self.backend == Backend::Sim {
            model::discretize::zoh(&lin.a, &lin.b_force, cfg.step_s)?;
            SimTransducer::new(&self.vehicle, &t, &self.sim, self.seed)?;
        }
        Ok(())
    }

    fn loop_config(&self) -> LoopConfig {
        LoopConfig {
            step_s: self.sim.step_s,
            record_rate_hz: self.record_rate_hz,
            gust_amplitude: self.sim.gust_amplitude_deg.to_radians(),
            stop: self.stop.clone(),
            realtime: self.realtime || self.backend == Backend::Rig,
            deadline: None,
            inject_stall: None,
        }
    }

    /// Flies the nonlinear prediction of this run (deterministic; no noise).
    pub fn predict(&self) -> Result<Vec<Sample>> {
        self.predict_at(&trim(&self.vehicle, self.trim_mode)?)
    }

    fn predict_at(&self, t: &Trim) -> Result<Vec<Sample>> {
        // The stop flag ends a long prediction too (a cancelled run does not wait for it).
        let cfg = LoopConfig { realtime: false, ..self.loop_config() };
        let mut out = Vec::with_capacity(sample_count(&self.timeline, &cfg)?);
        let mut plant = NonlinearPlant::new(&self.vehicle, t, &self.sim)?;
        let mut cascade = self.controller.cascade();
        fly(&mut plant, &mut cascade, &self.vehicle, t, &self.timeline, &cfg, &mut out)?;
        Ok(out)
    }

    /// The content key of [`RunSpec::prepare`]'s result: a hash of everything it depends on
    /// (vehicle as resolved, simulated-transducer settings, timeline, trim mode, recording
    /// rate, the controller's dynamics), never the seed nor the point's place in a sweep.
    pub fn prepared_key(&self) -> String {
        let inputs = serde_json::json!({
            "vehicle": self.vehicle.config,
            "sim": self.sim,
            "timeline": self.timeline,
            "trim": self.trim_mode,
            "record_rate_hz": self.record_rate_hz.to_bits(),
            "controller": self.controller.content_hash(),
        });
        model::hash::source_hash(&inputs.to_string())
    }

    /// The content key of [`RunSpec::preflight`]'s answer: [`RunSpec::prepared_key`] and the
    /// backend (the seed only seeds the noise, which every seed accepts).
    pub fn preflight_key(&self) -> String {
        format!("{}:{}", self.prepared_key(), self.backend.name())
    }

    /// Trims, linearises, discretises and flies the prediction: the seed-free part of a run.
    pub fn prepare(&self) -> Result<Prepared> {
        let mut p = self.prepare_model()?;
        p.prediction = Arc::new(self.predict_at(&p.trim)?);
        Ok(p)
    }

    /// [`RunSpec::prepare`] without the prediction (left empty).
    fn prepare_model(&self) -> Result<Prepared> {
        let trim = trim(&self.vehicle, self.trim_mode)?;
        let linear = linearize(&self.vehicle, &trim);
        let discrete = model::discretize::zoh(&linear.a, &linear.b_force, self.sim.step_s)?;
        let loop_figures = if self.timeline.open_loop { Vec::new() } else { self.loop_figures(&linear) };
        Ok(Prepared { trim, linear, discrete, prediction: Arc::default(), loop_figures })
    }

    /// The `predicted_*` metrics of this run's configuration without flying its prediction
    /// (docs/model.md §10): what a judge computes again to check a reported figure.
    pub fn predicted_figures(&self) -> Result<Vec<(&'static str, f64)>> {
        if self.timeline.open_loop {
            return Ok(Vec::new());
        }
        let trim = trim(&self.vehicle, self.trim_mode)?;
        Ok(self.loop_figures(&linearize(&self.vehicle, &trim)))
    }

    /// The docs/model.md §10 analysis of this run's controller on its linear model with the
    /// backend's servo and delay, as the `predicted_*` metrics; a loop that never crosses (an
    /// infinite margin) leaves its margin out, and so does an analysis that cannot be made.
    fn loop_figures(&self, linear: &model::linearize::LinearModel) -> Vec<(&'static str, f64)> {
        let setup = LoopSetup { actuator: self.sim.actuator, delay_s: self.sim.delay_s };
        let Ok(r) = analyze_loop(linear, &self.controller, &setup) else { return Vec::new() };
        let db = |g: Option<f64>| g.filter(|g| *g > 0.0).map(|g| 20.0 * g.log10());
        let (inner, outer) = (&r.inner.margins, &r.outer.margins);
        let delay_ms = match (inner.phase_margin_deg, inner.phase_margin_rad_s) {
            (Some(pm), Some(w)) if w > 0.0 => Some((pm.max(0.0).to_radians() / w) * 1e3),
            _ => None,
        };
        [
            ("predicted_inner_gain_margin_db", db(inner.gain_margin)),
            ("predicted_inner_phase_margin_deg", inner.phase_margin_deg),
            ("predicted_delay_margin_ms", delay_ms),
            ("predicted_outer_gain_margin_db", db(outer.gain_margin)),
            ("predicted_outer_phase_margin_deg", outer.phase_margin_deg),
            ("predicted_sensitivity_peak", Some(r.inner.sensitivity_peak)),
        ]
        .into_iter()
        .filter_map(|(name, v)| v.filter(|v| v.is_finite()).map(|v| (name, v)))
        .collect()
    }

    /// Runs the backend through the schedule, publishing to `telemetry` as it goes;
    /// `prediction` is what [`RunSpec::predict`] returned.
    pub fn execute<T: Telemetry>(&self, prediction: Vec<Sample>, telemetry: &mut T) -> Result<RunOutcome> {
        let mut p = self.prepare_model()?;
        p.prediction = Arc::new(prediction);
        self.execute_prepared(&p, telemetry)
    }

    /// Runs the backend through the schedule with the seed-free part already computed
    /// (`prepared` must come from this spec's [`RunSpec::prepared_key`]).
    pub fn execute_prepared<T: Telemetry>(
        &self,
        prepared: &Prepared,
        telemetry: &mut T,
    ) -> Result<RunOutcome> {
        self.sim.validate()?;
        let t = prepared.trim;
        let cfg = self.loop_config();
        let mut trace = Vec::with_capacity(sample_count(&self.timeline, &cfg)?);
        let mut cascade = self.controller.cascade();
        let mut sink = Tee(&mut trace, telemetry);
        let stats = match self.backend {
            Backend::Sim => {
                let backend = SimTransducer::new(&self.vehicle, &t, &self.sim, self.seed)?;
                // Tare over 0.2 s with the surfaces at trim, as the rig does before a run.
                let tare = (0.2 / cfg.step_s).round() as usize;
                let mount = Mount::of(&self.vehicle);
                let mut plant =
                    HybridPlant::from_discrete(backend, mount, prepared.discrete, &t, cfg.step_s, tare);
                fly(&mut plant, &mut cascade, &self.vehicle, &t, &self.timeline, &cfg, &mut sink)?
            }
            Backend::Nonlinear => {
                let mut plant = NonlinearPlant::new(&self.vehicle, &t, &self.sim)?;
                fly(&mut plant, &mut cascade, &self.vehicle, &t, &self.timeline, &cfg, &mut sink)?
            }
            Backend::Rig => {
                let rig = self.rig.as_ref().ok_or_else(|| {
                    Error::Config("no rig configured: a rig run needs a [rig] configuration".into())
                })?;
                let run = rig::realtime::RigRun {
                    rig,
                    vehicle: &self.vehicle,
                    controller: &self.controller,
                    trim: &t,
                    timeline: &self.timeline,
                    cfg: &cfg,
                    expected_samples: sample_count(&self.timeline, &cfg)?,
                };
                rig::realtime::fly_rig(&run, &mut cascade, &mut sink)?
            }
        };
        let set = MetricSettings::spec(t.state.theta).with_band(self.timeline.settling);
        let prediction = prepared.prediction.clone();
        let mut metrics = compute(&trace, &prediction, &self.timeline.steps, &set);
        if let Some(timing) = stats.timing {
            metrics.values.extend(timing.metrics());
        }
        if let Some(transport) = stats.transport {
            metrics.values.extend(transport.metrics());
        }
        metrics.values.extend(prepared.loop_figures.iter().map(|(k, v)| (k.to_string(), *v)));
        if let Some(d) = stats.tare_drift {
            metrics.values.insert("rig_tare_drift_n".into(), d.drift_n);
        }
        Ok(RunOutcome { trace, prediction, metrics, stats })
    }

    /// The transducer reading with the tunnel stopped (weight and sensor bias only), when the
    /// backend knows it: the zero that makes the recorded counts absolute forces (identification).
    pub fn no_flow_zero(&self) -> Result<Option<sim::transducer::Counts>> {
        if self.backend != Backend::Sim {
            return Ok(None);
        }
        let t = trim(&self.vehicle, self.trim_mode)?;
        Ok(Some(SimTransducer::new(&self.vehicle, &t, &self.sim, self.seed)?.no_flow_counts()))
    }

    /// Prediction, then the run, without a recorder.
    pub fn run(&self) -> Result<RunOutcome> {
        self.execute_prepared(&self.prepare()?, &mut Discard)
    }
}
