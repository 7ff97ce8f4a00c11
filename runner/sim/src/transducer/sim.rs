//! The simulated transducer backend (docs/model.md §8): command → transport delay → servos →
//! forces of docs/model.md §3 on the static vehicle (with the gust at the fins) → hydrodynamic
//! noise → transducer wrench with weight, bias and sensor noise → quantised counts.

use super::{Counts, Gust, Mount, Reading, SurfaceForces, TransducerBackend, Wrench};
use model::actuator::{ActuatorConfig, Servo};
use model::delay::TransportDelay;
use model::error::{Result, config_err};
use model::noise::{BandNoise, Rng};
use model::trim::Trim;
use model::vehicle::{State, Surfaces, Vehicle, VehicleConfig};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Settings of the simulated transducer (docs/model.md §8); every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Total loop delay on the command path, s (default 0.1, paper).
    pub delay_s: f64,
    /// Step h of the hybrid loop, s (default 0.001).
    pub step_s: f64,
    /// Servo dynamics of both surfaces (default ω = 35 rad/s, ζ = 0.7, estimates).
    pub actuator: ActuatorConfig,
    /// Gust amplitude used when the gust is switched on without one, degrees (default 1).
    pub gust_amplitude_deg: f64,
    /// RMS of the unmodelled hydrodynamic z-force on each surface, N (default 0.05).
    pub hydro_noise_n_rms: f64,
    /// Band of that force, [low, high] Hz (default [3, 15]).
    pub hydro_noise_band_hz: [f64; 2],
    /// Sensor noise RMS on each force axis, N (default 0.01).
    pub sensor_noise_force_n_rms: f64,
    /// Sensor noise RMS on each torque axis, N m (default 0.001).
    pub sensor_noise_torque_nm_rms: f64,
    /// Sensor zero offset on Fx, Fy, Fz in sensor axes, N (default [0.8, −0.3, 2.5]; the tare removes it).
    pub bias_force_n: [f64; 3],
    /// Sensor zero offset on Tx, Ty, Tz in sensor axes, N m (default [0.01, 0.05, −0.02]).
    pub bias_torque_nm: [f64; 3],
    /// Random parts on (default true); false removes hydrodynamic and sensor noise.
    pub noise: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            delay_s: 0.1,
            step_s: 0.001,
            actuator: ActuatorConfig::default(),
            gust_amplitude_deg: 1.0,
            hydro_noise_n_rms: 0.05,
            hydro_noise_band_hz: [3.0, 15.0],
            sensor_noise_force_n_rms: 0.01,
            sensor_noise_torque_nm_rms: 0.001,
            bias_force_n: [0.8, -0.3, 2.5],
            bias_torque_nm: [0.01, 0.05, -0.02],
            noise: true,
        }
    }
}

impl SimConfig {
    /// The defaults with `vehicle`'s identified servo and gust amplitude in their place.
    pub fn for_vehicle(vehicle: &VehicleConfig) -> Self {
        let mut sim = Self::default();
        if let Some(a) = vehicle.actuator {
            sim.actuator = a;
        }
        if let Some(g) = vehicle.gust_amplitude_deg {
            sim.gust_amplitude_deg = g;
        }
        sim
    }

    /// Checks every value, with a message naming the field, the rule and the value.
    pub fn validate(&self) -> Result<()> {
        let c = self;
        let [lo, hi] = c.hydro_noise_band_hz;
        let [bfx, bfy, bfz] = c.bias_force_n;
        let [btx, bty, btz] = c.bias_torque_nm;
        let finite = [
            ("delay_s", c.delay_s),
            ("step_s", c.step_s),
            ("gust_amplitude_deg", c.gust_amplitude_deg),
            ("hydro_noise_n_rms", c.hydro_noise_n_rms),
            ("hydro_noise_band_hz[0]", lo),
            ("hydro_noise_band_hz[1]", hi),
            ("sensor_noise_force_n_rms", c.sensor_noise_force_n_rms),
            ("sensor_noise_torque_nm_rms", c.sensor_noise_torque_nm_rms),
            ("bias_force_n[0]", bfx),
            ("bias_force_n[1]", bfy),
            ("bias_force_n[2]", bfz),
            ("bias_torque_nm[0]", btx),
            ("bias_torque_nm[1]", bty),
            ("bias_torque_nm[2]", btz),
        ];
        for (name, v) in finite {
            if !v.is_finite() {
                return Err(config_err(format!("sim: {name} must be a finite number, got {v}")));
            }
        }
        if c.step_s <= 0.0 {
            return Err(config_err(format!("sim: step_s must be > 0 s, got {}", c.step_s)));
        }
        if c.delay_s < 0.0 {
            return Err(config_err(format!("sim: delay_s must be >= 0 s, got {}", c.delay_s)));
        }
        let rms = [
            ("hydro_noise_n_rms", c.hydro_noise_n_rms),
            ("sensor_noise_force_n_rms", c.sensor_noise_force_n_rms),
            ("sensor_noise_torque_nm_rms", c.sensor_noise_torque_nm_rms),
        ];
        for (name, v) in rms {
            if v < 0.0 {
                return Err(config_err(format!("sim: {name} must be >= 0, got {v}")));
            }
        }
        let nyquist = 0.5 / c.step_s;
        if !(lo > 0.0 && lo < hi) {
            return Err(config_err(format!(
                "sim: hydro_noise_band_hz must be [low, high] with 0 < low < high, got [{lo}, {hi}]"
            )));
        }
        if hi >= nyquist {
            return Err(config_err(format!(
                "sim: hydro_noise_band_hz high edge {hi} Hz must be below the Nyquist frequency {nyquist} Hz \
                 of step_s = {} s",
                c.step_s
            )));
        }
        c.actuator.validate().map_err(|e| config_err(format!("sim: {e}")))?;
        Ok(())
    }
}

/// Steps between exact re-evaluations of the gust sine; in between it is advanced by rotation.
const GUST_REANCHOR_STEPS: u32 = 1000;

/// The gust generator: flow angle A sin(2π f (t − t_on) + φ) at the fins while on. The sine is
/// advanced by a fixed rotation per step h (re-anchored on sin() every 1000 steps, and
/// whenever t did not advance by exactly h), so a read costs no trigonometry.
#[derive(Clone, Copy, Debug, Default)]
struct GustState {
    on: bool,
    amplitude: f64,
    frequency_hz: f64,
    /// φ as a fraction of a cycle.
    phase_cycles: f64,
    t_on: f64,
    /// sin and cos of the phase at `last_t`.
    sin: f64,
    cos: f64,
    last_t: f64,
    since_anchor: u32,
    /// sin and cos of one step's phase advance 2π f h.
    step_sin: f64,
    step_cos: f64,
}

impl GustState {
    fn new(amplitude: f64, frequency_hz: f64, phase_rad: f64, t_on: f64, h: f64) -> Self {
        let (step_sin, step_cos) = (TAU * frequency_hz * h).sin_cos();
        Self {
            on: true,
            amplitude,
            frequency_hz,
            phase_cycles: phase_rad / TAU,
            t_on,
            last_t: f64::NAN,
            step_sin,
            step_cos,
            ..Self::default()
        }
    }

    /// The gust angle at `t`, rad; `h` is the step since the previous call.
    #[inline]
    fn angle(&mut self, t: f64, h: f64) -> f64 {
        if !self.on {
            return 0.0;
        }
        let one_step = (t - self.last_t - h).abs() <= 1e-6 * h;
        if one_step && self.last_t >= self.t_on && self.since_anchor < GUST_REANCHOR_STEPS {
            let (s, c) = (self.sin, self.cos);
            self.sin = s * self.step_cos + c * self.step_sin;
            self.cos = c * self.step_cos - s * self.step_sin;
            self.since_anchor += 1;
        } else {
            let cycles = self.frequency_hz * (t - self.t_on).max(0.0) + self.phase_cycles;
            (self.sin, self.cos) = (TAU * (cycles - cycles.floor())).sin_cos();
            self.since_anchor = 0;
        }
        self.last_t = t;
        self.amplitude * self.sin
    }
}

/// The random parts: hydrodynamic force per surface and sensor noise per axis.
#[derive(Clone, Debug)]
struct Noise {
    hydro_cav: BandNoise,
    hydro_fin: BandNoise,
    sensor: Rng,
    force_rms: f64,
    torque_rms: f64,
}

/// The simulated transducer of docs/model.md §8 on a static vehicle (u = V, w = q = 0, θ = θ0).
/// Each `read` advances exactly one step h; nothing allocates after construction.
#[derive(Clone, Debug)]
pub struct SimTransducer {
    vehicle: Vehicle,
    /// The static trim state the forces are evaluated at.
    state: State,
    mount: Mount,
    step_s: f64,
    delay: TransportDelay<Surfaces>,
    cav: Servo,
    fin: Servo,
    /// The command taking effect at the start of the next step.
    held: Surfaces,
    /// A command issued for a later step than the next one (time, value).
    pending: Option<(f64, Surfaces)>,
    last_read_t: f64,
    /// The delayed command the servos were driven with over the last step.
    input: Surfaces,
    gust: GustState,
    default_gust_amplitude: f64,
    /// Weight at the c.g. plus the bias, body axes.
    fixed: Wrench,
    noise: Option<Noise>,
}

impl SimTransducer {
    /// A backend for `vehicle` resting at `trim` (surfaces at the trim deflections, the
    /// delay line filled with them), with random streams from `seed`.
    pub fn new(vehicle: &Vehicle, trim: &Trim, cfg: &SimConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let h = cfg.step_s;
        let rate = vehicle.config.rate_limit_rad_s;
        let surf = trim.surfaces;
        let cav = Servo::new(&cfg.actuator, h, vehicle.cav_limit, rate, surf.cav)?;
        let fin = Servo::new(&cfg.actuator, h, vehicle.fin_limit, rate, surf.fin)?;
        let start = Surfaces { cav: cav.position(), fin: fin.position() };
        let delay =
            TransportDelay::new(cfg.delay_s, h, start).map_err(|e| config_err(format!("sim: {e}")))?;
        let state = State { u: trim.state.u, w: 0.0, q: 0.0, theta: trim.state.theta };
        let mount = Mount::of(vehicle);
        // The strut carries the weight, acting at the c.g. (l_cav − x_cav forward of the
        // transducer centre); the transducer sees it until the tare.
        let weight = vehicle.gravity(state.theta);
        let l_cg = vehicle.config.l_cav - vehicle.config.x_cav;
        let r = vehicle.sensor_to_body;
        let fixed = Wrench {
            force: Vector3::new(weight.x, 0.0, weight.z) + r * Vector3::from(cfg.bias_force_n),
            torque: Vector3::new(0.0, -l_cg * weight.z, 0.0) + r * Vector3::from(cfg.bias_torque_nm),
        };
        let noise = if cfg.noise {
            let mut rng = Rng::new(seed);
            let band = cfg.hydro_noise_band_hz;
            let nerr = |e: model::Error| config_err(format!("sim: {e}"));
            Some(Noise {
                hydro_cav: BandNoise::new(cfg.hydro_noise_n_rms, band, h, rng.split()).map_err(nerr)?,
                hydro_fin: BandNoise::new(cfg.hydro_noise_n_rms, band, h, rng.split()).map_err(nerr)?,
                sensor: rng.split(),
                force_rms: cfg.sensor_noise_force_n_rms,
                torque_rms: cfg.sensor_noise_torque_nm_rms,
            })
        } else {
            None
        };
        Ok(Self {
            vehicle: vehicle.clone(),
            state,
            mount,
            step_s: h,
            delay,
            cav,
            fin,
            held: start,
            pending: None,
            last_read_t: -h,
            input: start,
            gust: GustState::default(),
            default_gust_amplitude: cfg.gust_amplitude_deg.to_radians(),
            fixed,
            noise,
        })
    }

    /// The noise-free reading with the tunnel stopped (weight and bias, no flow): the zero
    /// an identification subtracts to get absolute surface forces.
    pub fn no_flow_counts(&self) -> Counts {
        self.mount.to_counts(&self.fixed)
    }

    /// The step h, s.
    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    /// The delayed command the servos were driven with over the step that ended at the last read.
    pub fn servo_input(&self) -> Surfaces {
        self.input
    }

    /// The servos' positions now, rad.
    pub fn surfaces(&self) -> Surfaces {
        Surfaces { cav: self.cav.position(), fin: self.fin.position() }
    }

    /// The servos' rates now, rad/s.
    pub fn rates(&self) -> Surfaces {
        Surfaces { cav: self.cav.rate(), fin: self.fin.rate() }
    }

    /// Whether a command issued at `t` is held from the start of the next step.
    #[inline]
    fn effective_next(&self, t: f64) -> bool {
        t <= self.last_read_t + 0.5 * self.step_s
    }
}

impl TransducerBackend for SimTransducer {
    /// Holds `cmd` from the first step that starts at or after `t`, whether it is called
    /// before or after the read at `t`. Non-finite components keep the previous command;
    /// a second command ahead of the same step replaces the first.
    fn command(&mut self, t: f64, cmd: Surfaces) {
        let prev = self.pending.map_or(self.held, |(_, c)| c);
        let keep = |x: f64, old: f64| if x.is_finite() { x } else { old };
        let cmd = Surfaces { cav: keep(cmd.cav, prev.cav), fin: keep(cmd.fin, prev.fin) };
        if !t.is_finite() || self.effective_next(t) {
            self.held = cmd;
        } else {
            self.pending = Some((t, cmd));
        }
    }

    /// Amplitude (rad) and frequency (Hz) as given, phase zero at `t`. An amplitude of 0 or
    /// a non-finite one means "not given": the configured `gust_amplitude_deg` is used.
    /// A non-finite frequency or time switches the gust off.
    fn set_gust(&mut self, t: f64, gust: Gust) {
        let valid = gust.on && gust.frequency_hz.is_finite() && gust.phase_rad.is_finite() && t.is_finite();
        let amplitude = if gust.amplitude.is_finite() && gust.amplitude != 0.0 {
            gust.amplitude
        } else {
            self.default_gust_amplitude
        };
        self.gust = if valid {
            GustState::new(amplitude, gust.frequency_hz, gust.phase_rad, t, self.step_s)
        } else {
            GustState::default()
        };
    }

    /// Advances one step h, from t − h to `t`, and returns the reading at `t`.
    #[inline]
    fn read(&mut self, t: f64) -> Reading {
        let t = if t.is_finite() { t } else { self.last_read_t + self.step_s };
        if let Some((tc, cmd)) = self.pending
            && tc <= t - 0.5 * self.step_s
        {
            self.held = cmd;
            self.pending = None;
        }
        self.last_read_t = t;
        self.input = self.delay.step(self.held);
        let pos = Surfaces { cav: self.cav.step(self.input.cav), fin: self.fin.step(self.input.fin) };
        let gust = self.gust.angle(t, self.step_s);
        let c = self.vehicle.cavitator(&self.state, pos.cav);
        let f = self.vehicle.fins(&self.state, pos.fin, gust);
        let mut z = SurfaceForces { cav: c.z, fin: f.z };
        let mut w = self.fixed;
        if let Some(n) = &mut self.noise {
            z.cav += n.hydro_cav.step();
            z.fin += n.hydro_fin.step();
            let s = &mut n.sensor;
            w.force += Vector3::new(s.normal(), s.normal(), s.normal()) * n.force_rms;
            w.torque += Vector3::new(s.normal(), s.normal(), s.normal()) * n.torque_rms;
        }
        let surf = self.mount.combine(&z, c.x + f.x);
        w.force += surf.force;
        w.torque += surf.torque;
        let counts: Counts = self.mount.to_counts(&w);
        Reading { counts, surfaces: pos, gust_angle: gust, status: 0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::trim::{TrimMode, trim};
    use model::vehicle::VehicleConfig;

    fn setup(theta0_deg: f64, trim_cav_deg: f64, trim_fin_deg: f64) -> (Vehicle, Trim) {
        let mut c = VehicleConfig::preset("tunnel-scale-2015").unwrap();
        c.theta0_deg = theta0_deg;
        c.trim_cav_deg = trim_cav_deg;
        c.trim_fin_deg = trim_fin_deg;
        let v = c.build().unwrap();
        let t = trim(&v, TrimMode::Supported).unwrap();
        (v, t)
    }

    fn quiet() -> SimConfig {
        SimConfig { noise: false, ..SimConfig::default() }
    }

    fn t_of(k: usize) -> f64 {
        k as f64 * 1e-3
    }

    #[test]
    fn tared_split_recovers_the_model_forces_minus_trim() {
        let (v, trim) = setup(4.0, 1.5, -2.0);
        let mut sim = SimTransducer::new(&v, &trim, &quiet(), 1).unwrap();
        let m = Mount::of(&v);
        let tare = m.to_body(&sim.read(0.0).counts);
        let s = trim.state;
        let (z_c0, z_f0) = (v.cavitator(&s, trim.surfaces.cav).z, v.fins(&s, trim.surfaces.fin, 0.0).z);
        let span = (v.config.l_cav - v.config.l_fin).abs();
        let (cpf, cpt) = (v.config.counts_per_force, v.config.counts_per_torque);
        // One count of rounding on each of the tare and the sample.
        let tol_c = (1.0 / cpt + v.config.l_fin.abs() / cpf) / span;
        let tol_f = (1.0 / cpt + v.config.l_cav.abs() / cpf) / span;
        sim.command(0.0, Surfaces { cav: 6f64.to_radians(), fin: 3f64.to_radians() });
        let mut checked = 0;
        for k in 1..1500 {
            let r = sim.read(t_of(k));
            let got = m.split(&(m.to_body(&r.counts) - tare));
            let want_c = v.cavitator(&s, r.surfaces.cav).z - z_c0;
            let want_f = v.fins(&s, r.surfaces.fin, 0.0).z - z_f0;
            assert!((got.cav - want_c).abs() <= tol_c, "k {k}: cav {} vs {want_c}", got.cav);
            assert!((got.fin - want_f).abs() <= tol_f, "k {k}: fin {} vs {want_f}", got.fin);
            checked += usize::from(want_c.abs() > 0.1);
        }
        assert!(checked > 1000, "the command moved the surfaces: {checked}");
        assert!((sim.surfaces().cav - 6f64.to_radians()).abs() < 1e-6);
    }

    #[test]
    fn untared_reading_carries_weight_and_bias() {
        let (v, trim) = setup(0.0, 0.0, 0.0);
        let cfg = quiet();
        let mut sim = SimTransducer::new(&v, &trim, &cfg, 1).unwrap();
        let w = Mount::of(&v).to_body(&sim.read(0.0).counts);
        let drag = v.cavitator(&trim.state, 0.0).x;
        let mg = v.config.mass * v.config.g;
        assert!((w.force.z - (mg + cfg.bias_force_n[2])).abs() < 1e-5, "{w:?}");
        assert!((w.force.x - (drag + cfg.bias_force_n[0])).abs() < 1e-5, "{w:?}");
    }

    #[test]
    fn same_seed_same_readings_bit_for_bit() {
        let (v, trim) = setup(0.0, 0.0, 0.0);
        let run = |seed: u64| {
            let mut sim = SimTransducer::new(&v, &trim, &SimConfig::default(), seed).unwrap();
            sim.set_gust(1.0, Gust { on: true, amplitude: 0.02, frequency_hz: 0.5, phase_rad: 0.0 });
            let mut out = Vec::with_capacity(3000);
            for k in 0..3000 {
                let t = t_of(k);
                out.push(sim.read(t));
                if k % 25 == 0 {
                    sim.command(t, Surfaces { cav: 0.05 * (t * 3.0).sin(), fin: -0.02 });
                }
            }
            out
        };
        let (a, b, c) = (run(5), run(5), run(6));
        let bits = |r: &Reading| {
            (r.counts, r.surfaces.cav.to_bits(), r.surfaces.fin.to_bits(), r.gust_angle.to_bits())
        };
        assert!(a.iter().zip(&b).all(|(x, y)| bits(x) == bits(y)));
        let differ = a.iter().zip(&c).filter(|(x, y)| x.counts != y.counts).count();
        assert!(differ > 2900, "{differ}");
    }

    #[test]
    fn command_reaches_the_servo_after_the_delay() {
        let (v, trim) = setup(0.0, 0.0, 0.0);
        let cmd = Surfaces { cav: 0.05, fin: -0.03 };
        // Command at t = 0.5 s, issued after the read at 0.5 s or before it: same result.
        for before_read in [false, true] {
            let mut sim = SimTransducer::new(&v, &trim, &quiet(), 1).unwrap();
            for k in 0..=700 {
                let t = t_of(k);
                if before_read && k == 500 {
                    sim.command(t, cmd);
                }
                sim.read(t);
                if !before_read && k == 500 {
                    sim.command(t, cmd);
                }
                // The input held over (t − h, t] is the command from t − h = 0.5 + 0.1 on.
                let want = if k >= 601 { cmd } else { trim.surfaces };
                assert_eq!(sim.servo_input(), want, "k {k}, before_read {before_read}");
                if k <= 600 {
                    assert_eq!(sim.surfaces(), trim.surfaces, "k {k}: moved before the input did");
                }
            }
            assert!(sim.surfaces().cav > 0.0);
        }
    }

    #[test]
    fn the_gust_starts_at_its_phase_in_the_transducer() {
        let (v, trim) = setup(0.0, 0.0, 0.0);
        let mut sim = SimTransducer::new(&v, &trim, &quiet(), 1).unwrap();
        let (a, f, phase, t_on) = (1f64.to_radians(), 0.7, 2.0, 1.0);
        let g = Gust { on: true, amplitude: a, frequency_hz: f, phase_rad: phase };
        sim.set_gust(t_on, g);
        // Past a re-anchoring of the rotated sine, so both paths of the transducer are seen.
        for k in 1000..=3500 {
            let t = t_of(k);
            let want = a * (TAU * f * (t - t_on) + phase).sin();
            let got = sim.read(t).gust_angle;
            assert!((got - want).abs() < 1e-12, "t {t}: {got} vs {want}");
        }
        // At switch-on the flow angle is A sin φ, not 0.
        sim.set_gust(5.0, g);
        assert!((sim.read(5.0).gust_angle - a * phase.sin()).abs() < 1e-12);
    }

    #[test]
    fn gust_amplitude_at_the_fins_matches() {
        let (v, trim) = setup(0.0, 0.0, 0.0);
        let mut sim = SimTransducer::new(&v, &trim, &quiet(), 1).unwrap();
        let m = Mount::of(&v);
        let tare = m.to_body(&sim.read(0.0).counts);
        let (a, f) = (2f64.to_radians(), 0.5);
        sim.set_gust(0.0, Gust { on: true, amplitude: a, frequency_hz: f, phase_rad: 0.0 });
        let (mut peak_angle, mut peak_fin, mut peak_cav) = (0.0f64, 0.0f64, 0.0f64);
        for k in 1..=4000 {
            let t = t_of(k);
            let r = sim.read(t);
            assert!((r.gust_angle - a * (TAU * f * t).sin()).abs() < 1e-12, "t {t}");
            let got = m.split(&(m.to_body(&r.counts) - tare));
            peak_angle = peak_angle.max(r.gust_angle.abs());
            peak_fin = peak_fin.max(got.fin.abs());
            peak_cav = peak_cav.max(got.cav.abs());
        }
        let want_fin = (v.fins(&trim.state, 0.0, a).z - v.fins(&trim.state, 0.0, 0.0).z).abs();
        assert!((peak_angle - a).abs() < 1e-9, "{peak_angle}");
        assert!((peak_fin - want_fin).abs() < 1e-4, "{peak_fin} vs {want_fin}");
        assert!(peak_cav < 1e-4, "the cavitator ignores the gust: {peak_cav}");
        // Switched on without an amplitude: the configured default (1°).
        sim.set_gust(5.0, Gust { on: true, amplitude: 0.0, frequency_hz: 1.0, phase_rad: 0.0 });
        let r = sim.read(5.25);
        assert!((r.gust_angle - 1f64.to_radians()).abs() < 1e-12, "{}", r.gust_angle);
        sim.set_gust(6.0, Gust::default());
        assert_eq!(sim.read(6.001).gust_angle, 0.0);
    }

    #[test]
    fn noise_has_about_the_configured_size() {
        let (v, trim) = setup(0.0, 0.0, 0.0);
        let cfg = SimConfig {
            sensor_noise_force_n_rms: 0.0,
            sensor_noise_torque_nm_rms: 0.0,
            ..SimConfig::default()
        };
        let mut sim = SimTransducer::new(&v, &trim, &cfg, 3).unwrap();
        let m = Mount::of(&v);
        let quiet_tare = {
            let mut q = SimTransducer::new(&v, &trim, &quiet(), 3).unwrap();
            m.to_body(&q.read(0.0).counts)
        };
        let n = 200_000;
        let (mut sc, mut sf) = (0.0, 0.0);
        for k in 0..n {
            let got = m.split(&(m.to_body(&sim.read(t_of(k)).counts) - quiet_tare));
            sc += got.cav * got.cav;
            sf += got.fin * got.fin;
        }
        for rms in [(sc / n as f64).sqrt(), (sf / n as f64).sqrt()] {
            assert!((rms / cfg.hydro_noise_n_rms - 1.0).abs() < 0.05, "{rms}");
        }
    }

    #[test]
    fn config_defaults_and_unknown_fields() {
        let c: SimConfig = serde_json::from_str(r#"{"delay_s": 0.05, "actuator": {"zeta": 0.9}}"#).unwrap();
        assert_eq!(c.delay_s, 0.05);
        assert_eq!(c.actuator.omega_rad_s, 35.0);
        assert_eq!(c.step_s, SimConfig::default().step_s);
        let e = serde_json::from_str::<SimConfig>(r#"{"delay": 0.05}"#).unwrap_err().to_string();
        assert!(e.contains("unknown field `delay`"), "{e}");
    }

    #[test]
    fn bad_config_values_say_what_is_wrong() {
        let (v, trim) = setup(0.0, 0.0, 0.0);
        let d = SimConfig::default;
        let cases = [
            (SimConfig { delay_s: -0.1, ..d() }, "delay_s must be >= 0 s, got -0.1"),
            (SimConfig { delay_s: f64::NAN, ..d() }, "delay_s must be a finite number"),
            (SimConfig { step_s: 0.0, ..d() }, "step_s must be > 0 s"),
            (SimConfig { step_s: f64::INFINITY, ..d() }, "step_s must be a finite number"),
            (SimConfig { hydro_noise_n_rms: -0.05, ..d() }, "hydro_noise_n_rms must be >= 0"),
            (SimConfig { sensor_noise_force_n_rms: -1.0, ..d() }, "sensor_noise_force_n_rms must be >= 0"),
            (
                SimConfig { sensor_noise_torque_nm_rms: f64::NAN, ..d() },
                "sensor_noise_torque_nm_rms must be a finite",
            ),
            (SimConfig { hydro_noise_band_hz: [15.0, 3.0], ..d() }, "0 < low < high, got [15, 3]"),
            (SimConfig { hydro_noise_band_hz: [3.0, 600.0], ..d() }, "below the Nyquist frequency 500 Hz"),
            (
                SimConfig { bias_force_n: [0.0, f64::INFINITY, 0.0], ..d() },
                "bias_force_n[1] must be a finite",
            ),
            (SimConfig { gust_amplitude_deg: f64::NAN, ..d() }, "gust_amplitude_deg must be a finite"),
            (
                SimConfig { actuator: ActuatorConfig { omega_rad_s: -35.0, zeta: 0.7 }, ..d() },
                "omega_rad_s must be",
            ),
            (SimConfig { delay_s: 1e5, ..d() }, "more than"),
        ];
        for (cfg, want) in cases {
            let e = SimTransducer::new(&v, &trim, &cfg, 0).unwrap_err().to_string();
            assert!(e.contains(want), "{want}: {e}");
            assert!(e.starts_with("sim: "), "{e}");
        }
    }

    #[test]
    fn hostile_inputs_give_no_nan() {
        let (v, trim) = setup(0.0, 0.0, 0.0);
        let mut sim =
            SimTransducer::new(&v, &trim, &SimConfig { delay_s: 0.0, ..SimConfig::default() }, 0).unwrap();
        sim.command(0.0, Surfaces { cav: f64::NAN, fin: 1e9 });
        sim.set_gust(
            0.0,
            Gust { on: true, amplitude: f64::NAN, frequency_hz: f64::INFINITY, phase_rad: 0.0 },
        );
        for k in 0..500 {
            let r = sim.read(if k == 3 { f64::NAN } else { t_of(k) });
            assert!(r.surfaces.cav.is_finite() && r.surfaces.fin.abs() <= v.fin_limit && r.gust_angle == 0.0);
        }
        assert_eq!(sim.surfaces().fin, v.fin_limit);
    }

    /// Rough timing of `read` with noise and gust on: `cargo test -p runner --release -- --ignored read_timing --nocapture`.
    #[test]
    #[ignore]
    fn read_timing() {
        let (v, trim) = setup(0.0, 0.0, 0.0);
        let mut sim = SimTransducer::new(&v, &trim, &SimConfig::default(), 11).unwrap();
        sim.set_gust(0.0, Gust { on: true, amplitude: 0.0175, frequency_hz: 0.5, phase_rad: 0.0 });
        let n = 62_000;
        let mut best = f64::INFINITY;
        let mut sink = 0i64;
        for _ in 0..20 {
            let start = std::time::Instant::now();
            for k in 0..n {
                let t = t_of(k);
                if k % 25 == 0 {
                    sim.command(t, Surfaces { cav: 0.04 * (k as f64 * 1e-4).sin(), fin: 0.0 });
                }
                sink = sink.wrapping_add(std::hint::black_box(sim.read(t)).counts[2] as i64);
            }
            best = best.min(start.elapsed().as_secs_f64());
        }
        println!(
            "SimTransducer::read: {:.1} ns per call ({n} calls in {:.2} ms) [{sink}]",
            best / n as f64 * 1e9,
            best * 1e3
        );
    }
}
