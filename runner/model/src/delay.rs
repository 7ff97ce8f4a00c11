//! An exact transport delay on a fixed step (docs/model.md §8: the 0.1 s loop delay in simulation),
//! as a ring buffer allocated once.

use crate::error::{Result, config_err};
use crate::vehicle::Surfaces;

/// A value that can be linearly interpolated, for delays that are not whole steps.
pub trait Lerp: Copy {
    /// (1 − f) a + f b.
    fn lerp(a: Self, b: Self, f: f64) -> Self;
}

impl Lerp for f64 {
    #[inline]
    fn lerp(a: f64, b: f64, f: f64) -> f64 {
        a + (b - a) * f
    }
}

impl<const N: usize> Lerp for [f64; N] {
    #[inline]
    fn lerp(a: Self, b: Self, f: f64) -> Self {
        std::array::from_fn(|i| f64::lerp(a[i], b[i], f))
    }
}

impl Lerp for Surfaces {
    #[inline]
    fn lerp(a: Self, b: Self, f: f64) -> Self {
        Surfaces { cav: f64::lerp(a.cav, b.cav, f), fin: f64::lerp(a.fin, b.fin, f) }
    }
}

/// Longest delay accepted, in steps (bounds the one allocation).
pub const MAX_DELAY_STEPS: f64 = 1.0e7;

/// Tolerance, in steps, within which a delay counts as a whole number of steps.
const WHOLE_STEP_TOL: f64 = 1e-9;

/// y_k = x_{k−n} with n = delay_s / step_s. When n is within 1e-9 of an integer it is
/// rounded and the delay is exact; otherwise, with n = d + f (0 < f < 1), the output is
/// the linear interpolation (1 − f) x_{k−d} + f x_{k−d−1} of the two neighbouring samples.
/// Samples before the first push read as the initial value.
#[derive(Clone, Debug)]
pub struct TransportDelay<T> {
    buf: Box<[T]>,
    /// Index the next input is written to.
    head: usize,
    /// Whole steps d of the delay.
    whole: usize,
    /// Fraction f of a step; 0 for a whole-step delay.
    frac: f64,
    initial: T,
}

impl<T: Lerp> TransportDelay<T> {
    /// A delay of `delay_s` seconds at step `step_s`, its history filled with `initial` (the trim).
    pub fn new(delay_s: f64, step_s: f64, initial: T) -> Result<Self> {
        if !(step_s.is_finite() && step_s > 0.0) {
            return Err(config_err(format!(
                "transport delay: step must be a finite number > 0 s, got {step_s}"
            )));
        }
        if !(delay_s.is_finite() && delay_s >= 0.0) {
            return Err(config_err(format!(
                "transport delay: delay must be a finite number >= 0 s, got {delay_s}"
            )));
        }
        let n = delay_s / step_s;
        if n > MAX_DELAY_STEPS {
            return Err(config_err(format!(
                "transport delay: {delay_s} s at step {step_s} s is {n:.0} steps, more than {MAX_DELAY_STEPS:.0}"
            )));
        }
        let (whole, frac) = if (n - n.round()).abs() <= WHOLE_STEP_TOL {
            (n.round() as usize, 0.0)
        } else {
            (n.floor() as usize, n - n.floor())
        };
        // x_k … x_{k−d−1}: d + 2 samples.
        let buf = vec![initial; whole + 2].into_boxed_slice();
        Ok(Self { buf, head: 0, whole, frac, initial })
    }

    /// Pushes this step's input and returns this step's delayed output. No allocation.
    #[inline]
    pub fn step(&mut self, x: T) -> T {
        let len = self.buf.len();
        self.buf[self.head] = x;
        let back = |k: usize| {
            let i = self.head + len - k;
            if i >= len { i - len } else { i }
        };
        let a = self.buf[back(self.whole)];
        let out = if self.frac == 0.0 { a } else { T::lerp(a, self.buf[back(self.whole + 1)], self.frac) };
        self.head = if self.head + 1 == len { 0 } else { self.head + 1 };
        out
    }

    /// The delay in steps, n = d + f.
    pub fn steps(&self) -> f64 {
        self.whole as f64 + self.frac
    }

    /// Fills the history with `value`, as at construction.
    pub fn reset(&mut self, value: T) {
        self.buf.fill(value);
        self.initial = value;
        self.head = 0;
    }

    /// The value the history was filled with.
    pub fn initial(&self) -> T {
        self.initial
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_step_delay_is_exact() {
        // 0.1 s at 1 ms is 100.00000000000001 steps in floating point: rounds to 100.
        let mut d = TransportDelay::new(0.1, 0.001, -1.0).unwrap();
        assert_eq!(d.steps(), 100.0);
        for k in 0..1000 {
            let y = d.step(k as f64 * 0.5);
            let want = if k < 100 { -1.0 } else { (k - 100) as f64 * 0.5 };
            assert_eq!(y, want, "step {k}");
        }
    }

    #[test]
    fn zero_delay_passes_through() {
        let mut d = TransportDelay::new(0.0, 0.001, 0.0).unwrap();
        for k in 0..10 {
            assert_eq!(d.step(k as f64), k as f64);
        }
    }

    #[test]
    fn fractional_delay_interpolates_between_neighbours() {
        // 2.25 steps: y_k = 0.75 x_{k−2} + 0.25 x_{k−3}; a ramp is delayed exactly.
        let mut d = TransportDelay::new(0.00225, 0.001, 0.0).unwrap();
        assert!((d.steps() - 2.25).abs() < 1e-12);
        for k in 0..50 {
            let y = d.step(k as f64);
            if k >= 3 {
                assert!((y - (k as f64 - 2.25)).abs() < 1e-12, "step {k}: {y}");
            }
        }
        // The step after a jump 0 → 1 is interpolated, then reaches 1.
        let mut d = TransportDelay::new(0.0015, 0.001, 0.0).unwrap();
        let out: Vec<f64> = (0..5).map(|_| d.step(1.0)).collect();
        assert_eq!(out, vec![0.0, 0.5, 1.0, 1.0, 1.0]);
    }

    #[test]
    fn surfaces_and_arrays_are_delayed() {
        let mut d = TransportDelay::new(0.003, 0.001, Surfaces { cav: 0.1, fin: -0.1 }).unwrap();
        let s = Surfaces { cav: 0.2, fin: 0.3 };
        let out: Vec<Surfaces> = (0..4).map(|_| d.step(s)).collect();
        assert_eq!(out[2], d.initial());
        assert_eq!(out[3], s);
        let mut a = TransportDelay::new(0.0025, 0.001, [0.0; 2]).unwrap();
        let out: Vec<[f64; 2]> = (0..4).map(|_| a.step([1.0, 2.0])).collect();
        assert_eq!(out[2], [0.5, 1.0]);
        a.reset([3.0; 2]);
        assert_eq!(a.step([0.0; 2]), [3.0; 2]);
    }

    #[test]
    fn bad_settings_are_refused() {
        for (delay, step, want) in [
            (-0.1, 0.001, "delay must be"),
            (f64::NAN, 0.001, "delay must be"),
            (0.1, 0.0, "step must be"),
            (1e6, 1e-3, "more than"),
        ] {
            let e = TransportDelay::new(delay, step, 0.0).unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
    }
}
