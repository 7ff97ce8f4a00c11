//! The linear prediction (docs/model.md §7 with modelled forces): the linear model of docs/model.md §5
//! in its force-input form ẋ = A x + B_F [Z_c, Z_f], driven by the §3 surface forces on
//! the static vehicle — what the hybrid loop would fly on a perfect, noise-free
//! transducer. Comparing a hybrid run with it isolates the transducer chain.

use super::actuation::Actuation;
use super::{Observation, Plant};
use crate::transducer::{Gust, SurfaceForces, sim::SimConfig};
use model::Result;
use model::discretize::zoh;
use model::linearize::LinearModel;
use model::trim::Trim;
use model::vehicle::{State, Surfaces, Vehicle};
use nalgebra::{Matrix4, Matrix4x2, Vector2, Vector4};

/// Linear motion model with the servos, delay and gust of the simulated transducer; deterministic.
pub struct LinearPlant {
    vehicle: Vehicle,
    /// The static state the forces are evaluated at (u = V, w = q = 0, θ = θ0), as on the rig.
    at: State,
    trim: State,
    trim_forces: SurfaceForces,
    act: Actuation,
    phi: Matrix4<f64>,
    gamma: Matrix4x2<f64>,
    x: Vector4<f64>,
}

impl LinearPlant {
    /// Starts at `trim` with the linear model `linear` and the servo, delay and step of `cfg`.
    pub fn new(vehicle: &Vehicle, trim: &Trim, linear: &LinearModel, cfg: &SimConfig) -> Result<Self> {
        let h = cfg.step_s;
        let at = State { u: trim.state.u, w: 0.0, q: 0.0, theta: trim.state.theta };
        let trim_forces = SurfaceForces {
            cav: vehicle.cavitator(&at, trim.surfaces.cav).z,
            fin: vehicle.fins(&at, trim.surfaces.fin, 0.0).z,
        };
        let (phi, gamma) = zoh(&linear.a, &linear.b_force, h)?;
        Ok(Self {
            vehicle: vehicle.clone(),
            at,
            trim: trim.state,
            trim_forces,
            act: Actuation::new(vehicle, trim, cfg)?,
            phi,
            gamma,
            x: Vector4::zeros(),
        })
    }
}

impl Plant for LinearPlant {
    fn command(&mut self, _t: f64, cmd: Surfaces) {
        self.act.command(cmd);
    }

    fn set_gust(&mut self, t: f64, gust: Gust) {
        self.act.set_gust(t, gust);
    }

    #[inline]
    fn step(&mut self, t: f64) -> Observation {
        let d = self.act.step();
        let gust_angle = self.act.gust_angle(t);
        let forces = SurfaceForces {
            cav: self.vehicle.cavitator(&self.at, d.cav).z - self.trim_forces.cav,
            fin: self.vehicle.fins(&self.at, d.fin, gust_angle).z - self.trim_forces.fin,
        };
        self.x = self.phi * self.x + self.gamma * Vector2::new(forces.cav, forces.fin);
        let s = &self.trim;
        let state =
            State { u: s.u + self.x[0], w: s.w + self.x[1], q: s.q + self.x[2], theta: s.theta + self.x[3] };
        Observation { state, surfaces: d, forces, gust_angle, ..Observation::default() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transducer::{Mount, sim::SimTransducer};
    use model::linearize::linearize;
    use model::trim::{TrimMode, trim};
    use model::vehicle::VehicleConfig;

    #[test]
    fn it_flies_as_the_hybrid_plant_on_a_quiet_transducer() {
        let v = VehicleConfig::preset("tunnel-scale-2015").unwrap().build().unwrap();
        let t = trim(&v, TrimMode::Supported).unwrap();
        let lin = linearize(&v, &t);
        let cfg = SimConfig { noise: false, ..SimConfig::default() };
        let mut linear = LinearPlant::new(&v, &t, &lin, &cfg).unwrap();
        let sim = SimTransducer::new(&v, &t, &cfg, 1).unwrap();
        let mut hybrid =
            super::super::HybridPlant::new(sim, Mount::of(&v), &lin, &t, cfg.step_s, 200).unwrap();
        let cmd = Surfaces { cav: t.surfaces.cav + 2f64.to_radians(), fin: t.surfaces.fin };
        linear.command(0.0, cmd);
        hybrid.command(0.0, cmd);
        let mut worst = 0.0f64;
        for k in 1..=600 {
            let time = k as f64 * cfg.step_s;
            let (a, b) = (linear.step(time), hybrid.step(time));
            worst = worst.max((a.state.theta - b.state.theta).abs());
        }
        // Only the counts' quantisation (and the tare's rounding) separates the two.
        assert!(worst < 1e-3_f64.to_radians(), "worst |Δθ| {} deg", worst.to_degrees());
        assert!(linear.step(0.601).state.theta.abs() > 0.1f64.to_radians(), "the command moved θ");
    }
}
