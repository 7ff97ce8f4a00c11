//! The paper's prediction (spec §7 `nonlinear` mode): the full §3 model integrated by
//! RK4, behind the same servos and loop delay the simulated transducer has.

use super::{Observation, Plant};
use crate::Result;
use crate::actuator::Servo;
use crate::delay::TransportDelay;
use crate::transducer::{Gust, SurfaceForces, sim::SimConfig};
use crate::trim::Trim;
use crate::vehicle::{Loads, State, Surfaces, Vehicle};

/// Nonlinear vehicle with actuators and delay; deterministic and noise-free.
pub struct NonlinearPlant {
    vehicle: Vehicle,
    extra: Loads,
    trim_forces: SurfaceForces,
    delay: TransportDelay<Surfaces>,
    cav: Servo,
    fin: Servo,
    cmd: Surfaces,
    gust: Gust,
    gust_t0: f64,
    s: State,
    h: f64,
}

impl NonlinearPlant {
    /// Starts at `trim`, with the servo, delay and step of `cfg`.
    pub fn new(vehicle: &Vehicle, trim: &Trim, cfg: &SimConfig) -> Result<Self> {
        let h = cfg.step_s;
        let rate = vehicle.config.rate_limit_rad_s;
        let s = trim.state;
        let trim_forces = SurfaceForces {
            cav: vehicle.cavitator(&s, trim.surfaces.cav).z,
            fin: vehicle.fins(&s, trim.surfaces.fin, 0.0).z,
        };
        Ok(Self {
            vehicle: vehicle.clone(),
            extra: trim.extra(),
            trim_forces,
            delay: TransportDelay::new(cfg.delay_s, h, trim.surfaces)?,
            cav: Servo::new(&cfg.actuator, h, vehicle.cav_limit, rate, trim.surfaces.cav)?,
            fin: Servo::new(&cfg.actuator, h, vehicle.fin_limit, rate, trim.surfaces.fin)?,
            cmd: trim.surfaces,
            gust: Gust::default(),
            gust_t0: 0.0,
            s,
            h,
        })
    }

    #[inline]
    fn gust_angle(&self, t: f64) -> f64 {
        if self.gust.on {
            self.gust.amplitude * (std::f64::consts::TAU * self.gust.frequency_hz * (t - self.gust_t0)).sin()
        } else {
            0.0
        }
    }

    #[inline]
    fn f(&self, s: &State, d: &Surfaces, t: f64) -> [f64; 4] {
        self.vehicle.derivative(s, d, self.gust_angle(t), &self.extra).to_array()
    }
}

impl Plant for NonlinearPlant {
    fn command(&mut self, _t: f64, cmd: Surfaces) {
        self.cmd = cmd;
    }

    fn set_gust(&mut self, t: f64, gust: Gust) {
        if gust.on && !self.gust.on {
            self.gust_t0 = t;
        }
        self.gust = gust;
    }

    #[inline]
    fn step(&mut self, t: f64) -> Observation {
        let delayed = self.delay.step(self.cmd);
        let d = Surfaces { cav: self.cav.step(delayed.cav), fin: self.fin.step(delayed.fin) };
        let (h, t0) = (self.h, t - self.h);
        let x0 = self.s.to_array();
        let at = |k: &[f64; 4], c: f64| State::from_array(std::array::from_fn(|i| x0[i] + c * k[i]));
        let k1 = self.f(&self.s, &d, t0);
        let k2 = self.f(&at(&k1, h / 2.0), &d, t0 + h / 2.0);
        let k3 = self.f(&at(&k2, h / 2.0), &d, t0 + h / 2.0);
        let k4 = self.f(&at(&k3, h), &d, t);
        self.s = State::from_array(std::array::from_fn(|i| {
            x0[i] + h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        }));
        let gust_angle = self.gust_angle(t);
        let forces = SurfaceForces {
            cav: self.vehicle.cavitator(&self.s, d.cav).z - self.trim_forces.cav,
            fin: self.vehicle.fins(&self.s, d.fin, gust_angle).z - self.trim_forces.fin,
        };
        Observation { state: self.s, surfaces: d, forces, gust_angle, ..Observation::default() }
    }
}
