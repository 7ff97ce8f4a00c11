//! The paper's prediction (docs/model.md §7 `nonlinear` mode): the full §3 model integrated by
//! RK4, behind the same servos and loop delay the simulated transducer has.

use super::actuation::Actuation;
use super::{Observation, Plant};
use crate::transducer::{Gust, SurfaceForces, sim::SimConfig};
use model::Result;
use model::trim::Trim;
use model::vehicle::{Loads, State, Surfaces, Vehicle};

/// Nonlinear vehicle with actuators and delay; deterministic and noise-free.
pub struct NonlinearPlant {
    vehicle: Vehicle,
    extra: Loads,
    trim_forces: SurfaceForces,
    act: Actuation,
    s: State,
    h: f64,
    /// The vehicle is held at trim (open-loop characterisation): forces, no motion.
    fixed: bool,
}

impl NonlinearPlant {
    /// Starts at `trim`, with the servo, delay and step of `cfg`.
    pub fn new(vehicle: &Vehicle, trim: &Trim, cfg: &SimConfig) -> Result<Self> {
        let h = cfg.step_s;
        let s = trim.state;
        let trim_forces = SurfaceForces {
            cav: vehicle.cavitator(&s, trim.surfaces.cav).z,
            fin: vehicle.fins(&s, trim.surfaces.fin, 0.0).z,
        };
        Ok(Self {
            vehicle: vehicle.clone(),
            extra: trim.extra(),
            trim_forces,
            act: Actuation::new(vehicle, trim, cfg)?,
            s,
            h,
            fixed: false,
        })
    }

    #[inline]
    fn f(&self, s: &State, d: &Surfaces, t: f64) -> [f64; 4] {
        self.vehicle.derivative(s, d, self.act.gust_angle(t), &self.extra).to_array()
    }
}

impl Plant for NonlinearPlant {
    /// The vehicle does not move, so the fin's angle of attack is δf + α_gust.
    fn hold_static(&mut self) {
        self.fixed = true;
    }

    fn command(&mut self, _t: f64, cmd: Surfaces) {
        self.act.command(cmd);
    }

    fn set_gust(&mut self, t: f64, gust: Gust) {
        self.act.set_gust(t, gust);
    }

    #[inline]
    fn step(&mut self, t: f64) -> Observation {
        let d = self.act.step();
        let (h, t0) = (self.h, t - self.h);
        if !self.fixed {
            self.integrate(&d, h, t0, t);
        }
        let gust_angle = self.act.gust_angle(t);
        let forces = SurfaceForces {
            cav: self.vehicle.cavitator(&self.s, d.cav).z - self.trim_forces.cav,
            fin: self.vehicle.fins(&self.s, d.fin, gust_angle).z - self.trim_forces.fin,
        };
        Observation { state: self.s, surfaces: d, forces, gust_angle, ..Observation::default() }
    }
}

impl NonlinearPlant {
    /// One RK4 step of the state from `t0` to `t` under the deflections `d`.
    #[inline]
    fn integrate(&mut self, d: &Surfaces, h: f64, t0: f64, t: f64) {
        let d = *d;
        let x0 = self.s.to_array();
        let at = |k: &[f64; 4], c: f64| State::from_array(std::array::from_fn(|i| x0[i] + c * k[i]));
        let k1 = self.f(&self.s, &d, t0);
        let k2 = self.f(&at(&k1, h / 2.0), &d, t0 + h / 2.0);
        let k3 = self.f(&at(&k2, h / 2.0), &d, t0 + h / 2.0);
        let k4 = self.f(&at(&k3, h), &d, t);
        self.s = State::from_array(std::array::from_fn(|i| {
            x0[i] + h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::trim::{TrimMode, trim};
    use model::vehicle::VehicleConfig;

    #[test]
    fn a_static_vehicle_keeps_the_fin_angle_of_attack_at_its_deflection() {
        let v = VehicleConfig::preset("tunnel-scale-2015").unwrap().build().unwrap();
        let t = trim(&v, TrimMode::Supported).unwrap();
        let cfg = SimConfig { delay_s: 0.0, ..SimConfig::default() };
        let (mut held, mut free) =
            (NonlinearPlant::new(&v, &t, &cfg).unwrap(), NonlinearPlant::new(&v, &t, &cfg).unwrap());
        held.hold_static();
        let cmd = Surfaces { cav: 0.0, fin: 5f64.to_radians() };
        held.command(0.0, cmd);
        free.command(0.0, cmd);
        let (mut a, mut b) = (Observation::default(), Observation::default());
        for k in 1..=1000 {
            a = held.step(k as f64 * 1e-3);
            b = free.step(k as f64 * 1e-3);
        }
        assert_eq!(a.state, t.state, "the held vehicle does not move");
        let want = v.fins(&t.state, a.surfaces.fin, 0.0).z - v.fins(&t.state, 0.0, 0.0).z;
        assert!((a.forces.fin - want).abs() < 1e-12, "{} vs {want}", a.forces.fin);
        assert!(
            b.state.theta.abs() > 1e-3 && (b.forces.fin - want).abs() > 1e-3,
            "the free one moves: {b:?}"
        );
    }
}
