//! The hybrid simulation of docs/model.md §7 (paper eq. 26): the linear motion model driven by
//! cavitator and fin forces decomposed from transducer samples, integrated exactly.

use super::{Observation, Plant};
use crate::transducer::{BackendEvent, Gust, Mount, TransducerBackend, Wrench};
use model::discretize::zoh;
use model::linearize::LinearModel;
use model::trim::Trim;
use model::vehicle::{State, Surfaces};
use nalgebra::{Matrix4, Matrix4x2, Vector2, Vector4};

/// Linear model + transducer backend; the backend is where sim and rig differ.
pub struct HybridPlant<B> {
    backend: B,
    mount: Mount,
    tare: Wrench,
    trim: State,
    phi: Matrix4<f64>,
    gamma: Matrix4x2<f64>,
    x: Vector4<f64>,
    /// The last tare reading, shown as the observation at t = 0.
    initial: Option<Observation>,
}

impl<B: TransducerBackend> HybridPlant<B> {
    /// Tares the transducer over `tare_samples` steps with the surfaces at trim and the
    /// gust off (times before zero), then starts from the trim point.
    pub fn new(
        backend: B,
        mount: Mount,
        linear: &LinearModel,
        trim: &Trim,
        h: f64,
        tare_samples: usize,
    ) -> model::Result<Self> {
        Self::new_paced(backend, mount, linear, trim, h, tare_samples, &mut |_| {})
    }

    /// As [`HybridPlant::new`], calling `pace(k)` before tare sample k (a real-time run
    /// waits there for the sample's deadline: the loop's one pacer keeps the tare too).
    pub fn new_paced(
        backend: B,
        mount: Mount,
        linear: &LinearModel,
        trim: &Trim,
        h: f64,
        tare_samples: usize,
        pace: &mut dyn FnMut(u64),
    ) -> model::Result<Self> {
        let discrete = zoh(&linear.a, &linear.b_force, h)?;
        Ok(Self::from_discrete_paced(backend, mount, discrete, trim, h, tare_samples, pace))
    }

    /// As [`HybridPlant::new`] with the model already discretised at `h` (Φ, Γ of
    /// [`zoh`] over A and B_F): runs that share a model share its discretisation.
    pub fn from_discrete(
        backend: B,
        mount: Mount,
        discrete: (Matrix4<f64>, Matrix4x2<f64>),
        trim: &Trim,
        h: f64,
        tare_samples: usize,
    ) -> Self {
        Self::from_discrete_paced(backend, mount, discrete, trim, h, tare_samples, &mut |_| {})
    }

    /// As [`HybridPlant::from_discrete`], calling `pace(k)` before tare sample k.
    pub fn from_discrete_paced(
        mut backend: B,
        mount: Mount,
        (phi, gamma): (Matrix4<f64>, Matrix4x2<f64>),
        trim: &Trim,
        h: f64,
        tare_samples: usize,
        pace: &mut dyn FnMut(u64),
    ) -> Self {
        backend.set_gust(-(tare_samples as f64) * h, Gust::default());
        let mut sum = Wrench::default();
        let mut last = None;
        for k in 0..tare_samples {
            pace(k as u64);
            let t = -((tare_samples - k) as f64) * h;
            backend.command(t, trim.surfaces);
            let r = backend.read(t);
            let w = mount.to_body(&r.counts);
            sum.force += w.force;
            sum.torque += w.torque;
            last = Some(r);
        }
        let n = tare_samples.max(1) as f64;
        let tare = Wrench { force: sum.force / n, torque: sum.torque / n };
        // What the loop shows at t = 0: the last real reading, at trim (not zero counts).
        let initial = last.map(|r| Observation {
            state: trim.state,
            surfaces: r.surfaces,
            forces: mount.split(&(mount.to_body(&r.counts) - tare)),
            counts: r.counts,
            gust_angle: r.gust_angle,
            status: r.status,
        });
        Self { backend, mount, tare, trim: trim.state, phi, gamma, x: Vector4::zeros(), initial }
    }

    /// The tare the transducer was zeroed with (body axes).
    pub fn tare(&self) -> Wrench {
        self.tare
    }

    /// The backend, for its own diagnostics.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The backend, to adjust it between the tare and the run (e.g. its pacing).
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }
}

impl<B: TransducerBackend> Plant for HybridPlant<B> {
    fn initial(&self) -> Option<Observation> {
        self.initial
    }

    /// The measured forces no longer move the vehicle: the state stays at trim.
    fn hold_static(&mut self) {
        self.gamma = Matrix4x2::zeros();
        self.x = Vector4::zeros();
    }

    fn command(&mut self, t: f64, cmd: Surfaces) {
        self.backend.command(t, cmd);
    }

    fn set_gust(&mut self, t: f64, gust: Gust) {
        self.backend.set_gust(t, gust);
    }

    fn drain_events(&mut self, out: &mut dyn FnMut(BackendEvent)) {
        self.backend.drain_events(out);
    }

    #[inline]
    fn check(&mut self, t: f64) -> Option<crate::safety::Trip> {
        self.backend.check(t)
    }

    fn safe_stop(&mut self, t: f64) {
        self.backend.safe_stop(t);
    }

    #[inline]
    fn step(&mut self, t: f64) -> Observation {
        let r = self.backend.read(t);
        let forces = self.mount.split(&(self.mount.to_body(&r.counts) - self.tare));
        self.x = self.phi * self.x + self.gamma * Vector2::new(forces.cav, forces.fin);
        let s = &self.trim;
        let state =
            State { u: s.u + self.x[0], w: s.w + self.x[1], q: s.q + self.x[2], theta: s.theta + self.x[3] };
        Observation {
            state,
            surfaces: r.surfaces,
            forces,
            counts: r.counts,
            gust_angle: r.gust_angle,
            status: r.status,
        }
    }
}
