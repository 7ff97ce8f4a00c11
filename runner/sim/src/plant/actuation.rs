//! The command path the modelled plants share with the simulated transducer (docs/model.md §8):
//! transport delay, one servo per surface, and the gust generator's flow angle.

use crate::transducer::{Gust, sim::SimConfig};
use model::Result;
use model::actuator::Servo;
use model::delay::TransportDelay;
use model::trim::Trim;
use model::vehicle::{Surfaces, Vehicle};

/// Delay → servos on the surface command, and the gust state; no allocation per step.
pub struct Actuation {
    delay: TransportDelay<Surfaces>,
    cav: Servo,
    fin: Servo,
    cmd: Surfaces,
    gust: Gust,
    gust_t0: f64,
}

impl Actuation {
    /// At rest on the trim deflections, with the servo, delay and step of `cfg`.
    pub fn new(vehicle: &Vehicle, trim: &Trim, cfg: &SimConfig) -> Result<Self> {
        let (h, rate) = (cfg.step_s, vehicle.config.rate_limit_rad_s);
        Ok(Self {
            delay: TransportDelay::new(cfg.delay_s, h, trim.surfaces)?,
            cav: Servo::new(&cfg.actuator, h, vehicle.cav_limit, rate, trim.surfaces.cav)?,
            fin: Servo::new(&cfg.actuator, h, vehicle.fin_limit, rate, trim.surfaces.fin)?,
            cmd: trim.surfaces,
            gust: Gust::default(),
            gust_t0: 0.0,
        })
    }

    /// The newest surface command, held until the next.
    pub fn command(&mut self, cmd: Surfaces) {
        self.cmd = cmd;
    }

    /// Switches the gust generator; every switch-on at `t` (a restart while on too) starts its
    /// sine anew at its phase φ, as the transducer and the rig's generator do (docs/model.md §8).
    pub fn set_gust(&mut self, t: f64, gust: Gust) {
        if gust.on {
            self.gust_t0 = t;
        }
        self.gust = gust;
    }

    /// Gust flow angle at the fins at time `t`, rad.
    #[inline]
    pub fn gust_angle(&self, t: f64) -> f64 {
        if self.gust.on {
            let cycle = std::f64::consts::TAU * self.gust.frequency_hz * (t - self.gust_t0);
            self.gust.amplitude * (cycle + self.gust.phase_rad).sin()
        } else {
            0.0
        }
    }

    /// Advances one step: the delayed command through the servos; returns the actual deflections.
    #[inline]
    pub fn step(&mut self) -> Surfaces {
        let delayed = self.delay.step(self.cmd);
        Surfaces { cav: self.cav.step(delayed.cav), fin: self.fin.step(delayed.fin) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::trim::{TrimMode, trim};
    use model::vehicle::VehicleConfig;
    use std::f64::consts::TAU;

    #[test]
    fn the_gust_starts_at_its_phase_in_the_prediction() {
        let v = VehicleConfig::preset("tunnel-scale-2015").unwrap().build().unwrap();
        let t = trim(&v, TrimMode::Supported).unwrap();
        let mut pred = Actuation::new(&v, &t, &SimConfig { noise: false, ..SimConfig::default() }).unwrap();
        let (a, f, phase, t_on) = (1f64.to_radians(), 0.7, 2.0, 1.0);
        pred.set_gust(t_on, Gust { on: true, amplitude: a, frequency_hz: f, phase_rad: phase });
        for k in 1000..=3500 {
            let t = k as f64 * 1e-3;
            let want = a * (TAU * f * (t - t_on) + phase).sin();
            assert!((pred.gust_angle(t) - want).abs() < 1e-12, "prediction at t {t}");
        }
        // A second switch-on while on restarts the sine at its phase: A sin φ at that time.
        let t_again = 2.3;
        pred.set_gust(t_again, Gust { on: true, amplitude: a, frequency_hz: 1.1, phase_rad: phase });
        for k in 2300..=3000 {
            let t = k as f64 * 1e-3;
            let want = a * (TAU * 1.1 * (t - t_again) + phase).sin();
            assert!((pred.gust_angle(t) - want).abs() < 1e-12, "restarted prediction at t {t}");
        }
    }
}
