//! The cascade at run time (docs/model.md §9): q_ref = K_θ(θ_ref − θ), e = q_ref − q, and the
//! inner discrete state space from e to the cavitator command. Steps never allocate.

use super::Controller;
use nalgebra::DVector;

/// A running instance of a [`Controller`] with its preallocated state.
#[derive(Clone, Debug)]
pub struct Cascade {
    outer_kp: f64,
    sample_time_s: f64,
    a: nalgebra::DMatrix<f64>,
    b: DVector<f64>,
    /// C as a column, for a dot product.
    c: DVector<f64>,
    d: f64,
    x: DVector<f64>,
    next: DVector<f64>,
}

impl Cascade {
    /// The controller's matrices copied into a runtime with zero state.
    pub fn new(c: &Controller) -> Self {
        let n = c.inner.order();
        Self {
            outer_kp: c.outer_kp,
            sample_time_s: c.sample_time_s,
            a: c.inner.a.clone(),
            b: c.inner.b.clone(),
            c: c.inner.c.transpose(),
            d: c.inner.d,
            x: DVector::zeros(n),
            next: DVector::zeros(n),
        }
    }

    /// One sample: returns the unlimited cavitator command (rad, deviation from trim)
    /// from θ_ref, θ (rad) and q (rad/s), and advances the state. No allocation.
    #[inline]
    pub fn step(&mut self, theta_ref: f64, theta: f64, q: f64) -> f64 {
        let e = self.outer_kp * (theta_ref - theta) - q;
        let u = self.c.dot(&self.x) + self.d * e;
        self.next.gemv(1.0, &self.a, &self.x, 0.0);
        self.next.axpy(e, &self.b, 1.0);
        std::mem::swap(&mut self.x, &mut self.next);
        u
    }

    /// Zeroes the state (a new run).
    pub fn reset(&mut self) {
        self.x.fill(0.0);
        self.next.fill(0.0);
    }

    /// The inner controller's state x[k].
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }

    /// The outer pitch gain K_θ, (rad/s)/rad.
    pub fn outer_kp(&self) -> f64 {
        self.outer_kp
    }

    /// The sample time the controller was designed for, s.
    pub fn sample_time_s(&self) -> f64 {
        self.sample_time_s
    }
}

/// Limits a command to ±`limit` (rad); a NaN command holds trim (0) rather than
/// reaching the servo. Never panics.
#[inline]
pub fn limit(command: f64, limit: f64) -> f64 {
    if command.is_nan() {
        0.0
    } else if command > limit {
        limit
    } else if command < -limit {
        -limit
    } else {
        command
    }
}
