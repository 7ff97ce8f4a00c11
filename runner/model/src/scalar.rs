//! A number type the force model is generic over, so that one formula serves both
//! the fast `f64` path and exact derivatives by forward-mode differentiation (docs/model.md §5).

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The operations the nonlinear model of docs/model.md §3 needs.
pub trait Scalar:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + Neg<Output = Self>
{
    /// A constant (zero derivative).
    fn c(v: f64) -> Self;
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    /// Four-quadrant arctangent of `self / x`.
    fn atan2(self, x: Self) -> Self;
    fn sqrt(self) -> Self;
    /// The plain value.
    fn value(self) -> f64;
}

impl Scalar for f64 {
    #[inline(always)]
    fn c(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        f64::atan2(self, x)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self
    }
}

/// A value with its gradient with respect to `N` inputs (forward-mode dual number).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const N: usize> {
    pub v: f64,
    pub d: [f64; N],
}

impl<const N: usize> Dual<N> {
    /// The `i`-th independent variable at value `v`.
    pub fn var(v: f64, i: usize) -> Self {
        let mut d = [0.0; N];
        d[i] = 1.0;
        Self { v, d }
    }
    fn chain(self, v: f64, slope: f64) -> Self {
        Self { v, d: self.d.map(|x| x * slope) }
    }
    fn zip(self, o: Self, v: f64, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut d = [0.0; N];
        for (i, di) in d.iter_mut().enumerate() {
            *di = f(self.d[i], o.d[i]);
        }
        Self { v, d }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        self.zip(o, self.v + o.v, |a, b| a + b)
    }
}
impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        self.zip(o, self.v - o.v, |a, b| a - b)
    }
}
// The product and quotient rules use the other operators by design.
#[allow(clippy::suspicious_arithmetic_impl)]
impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        let (x, y) = (self.v, o.v);
        self.zip(o, x * y, |a, b| a * y + x * b)
    }
}
#[allow(clippy::suspicious_arithmetic_impl)]
impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    fn div(self, o: Self) -> Self {
        let (x, y) = (self.v, o.v);
        self.zip(o, x / y, |a, b| (a * y - x * b) / (y * y))
    }
}
impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    fn neg(self) -> Self {
        self.chain(-self.v, -1.0)
    }
}

impl<const N: usize> Scalar for Dual<N> {
    fn c(v: f64) -> Self {
        Self { v, d: [0.0; N] }
    }
    fn sin(self) -> Self {
        self.chain(self.v.sin(), self.v.cos())
    }
    fn cos(self) -> Self {
        self.chain(self.v.cos(), -self.v.sin())
    }
    fn atan2(self, x: Self) -> Self {
        // d atan2(y, x) = (x dy - y dx) / (x² + y²)
        let (y0, x0) = (self.v, x.v);
        let r2 = x0 * x0 + y0 * y0;
        self.zip(x, y0.atan2(x0), |dy, dx| (x0 * dy - y0 * dx) / r2)
    }
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        self.chain(r, 0.5 / r)
    }
    fn value(self) -> f64 {
        self.v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_of_a_composite_match_the_closed_form() {
        // f(a, b) = sin(a) * b / cos(b) + atan2(b, a), and g = sqrt(a² + b²)
        let (a0, b0) = (0.3, -1.1);
        let a = Dual::<2>::var(a0, 0);
        let b = Dual::<2>::var(b0, 1);
        let f = a.sin() * b / b.cos() + b.atan2(a);
        let r2 = a0 * a0 + b0 * b0;
        let dfa = a0.cos() * b0 / b0.cos() - b0 / r2;
        let dfb = a0.sin() * (b0.cos() + b0 * b0.sin()) / (b0.cos() * b0.cos()) + a0 / r2;
        assert!((f.d[0] - dfa).abs() < 1e-14, "{} vs {dfa}", f.d[0]);
        assert!((f.d[1] - dfb).abs() < 1e-14, "{} vs {dfb}", f.d[1]);
        assert!((f.v - (a0.sin() * b0 / b0.cos() + b0.atan2(a0))).abs() < 1e-15);
        let g = (a * a + b * b).sqrt();
        let r = r2.sqrt();
        assert!((g.d[0] - a0 / r).abs() < 1e-15 && (g.d[1] - b0 / r).abs() < 1e-15);
    }
}
