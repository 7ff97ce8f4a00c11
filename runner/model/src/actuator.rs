//! The surface servo (docs/model.md §8): a second-order actuator with position and rate limits.

use crate::error::{Result, config_err};
use nalgebra::Matrix2;
use serde::{Deserialize, Serialize};

/// Servo dynamics: ω²/(s² + 2ζωs + ω²) on the command; limits come from the vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorConfig {
    /// Natural frequency ω, rad/s (default 35, estimate).
    #[serde(default = "default_omega")]
    pub omega_rad_s: f64,
    /// Damping ratio ζ (default 0.7, estimate).
    #[serde(default = "default_zeta")]
    pub zeta: f64,
}

fn default_omega() -> f64 {
    35.0
}
fn default_zeta() -> f64 {
    0.7
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        Self { omega_rad_s: default_omega(), zeta: default_zeta() }
    }
}

impl ActuatorConfig {
    /// Checks that ω and ζ are finite and positive.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [("omega_rad_s", self.omega_rad_s), ("zeta", self.zeta)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(config_err(format!("actuator: {name} must be a finite number > 0, got {v}")));
            }
        }
        Ok(())
    }
}

/// One surface servo (docs/model.md §8): the linear part ω²/(s² + 2ζωs + ω²) stepped exactly
/// (zero-order-hold command, matrix exponential precomputed), then limited.
///
/// Limiter semantics, applied to the state after each linear step: the command is first
/// clamped to ±position limit (a non-finite command repeats the previous one); the rate
/// is clamped to ±rate limit and the position may move at most rate limit · h from where
/// it was; finally the position is clamped to ±position limit, and at a stop the rate
/// component pushing further out is zeroed (a hard stop, no windup). The limited state is
/// what the next step starts from, so the servo never overshoots its limits.
#[derive(Clone, Debug, PartialEq)]
pub struct Servo {
    /// e^{A h} for the state [position − command, rate].
    phi: [[f64; 2]; 2],
    /// rate limit · h: the farthest the position moves in one step.
    max_move: f64,
    position_limit: f64,
    rate_limit: f64,
    position: f64,
    rate: f64,
    command: f64,
}

impl Servo {
    /// A servo with dynamics `cfg`, step `step_s` (s), limits ±`position_limit` (rad) and
    /// ±`rate_limit` (rad/s), at rest at `initial` (rad, clamped to the limits).
    pub fn new(
        cfg: &ActuatorConfig,
        step_s: f64,
        position_limit: f64,
        rate_limit: f64,
        initial: f64,
    ) -> Result<Self> {
        cfg.validate()?;
        for (name, v) in [("step", step_s), ("position limit", position_limit), ("rate limit", rate_limit)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(config_err(format!("servo: {name} must be a finite number > 0, got {v}")));
            }
        }
        if !initial.is_finite() {
            return Err(config_err(format!("servo: initial position must be finite, got {initial}")));
        }
        let (w, z) = (cfg.omega_rad_s, cfg.zeta);
        let a = Matrix2::new(0.0, 1.0, -w * w, -2.0 * z * w) * step_s;
        crate::numeric::check_exp_input(a.as_slice(), 2, &format!("servo ω = {w} rad/s at step {step_s} s"))?;
        let e = a.exp();
        if e.iter().any(|v| !v.is_finite()) {
            return Err(config_err(format!("servo: cannot discretise ω = {w} rad/s at step {step_s} s")));
        }
        let mut s = Self {
            phi: [[e[(0, 0)], e[(0, 1)]], [e[(1, 0)], e[(1, 1)]]],
            max_move: rate_limit * step_s,
            position_limit,
            rate_limit,
            position: 0.0,
            rate: 0.0,
            command: 0.0,
        };
        s.reset(initial);
        Ok(s)
    }

    /// Advances one step h with `cmd` (rad) held over it; returns the new position (rad).
    #[inline]
    pub fn step(&mut self, cmd: f64) -> f64 {
        let lim = self.position_limit;
        if cmd.is_finite() {
            self.command = limit(cmd, -lim, lim);
        }
        let u = self.command;
        // Exact ZOH step of the error dynamics: the steady state is [u, 0].
        let e = self.position - u;
        let p = u + self.phi[0][0] * e + self.phi[0][1] * self.rate;
        let r = self.rate_limit;
        let mut v = limit(self.phi[1][0] * e + self.phi[1][1] * self.rate, -r, r);
        let mut p = limit(p, self.position - self.max_move, self.position + self.max_move);
        if p >= lim {
            p = lim;
            v = v.min(0.0);
        } else if p <= -lim {
            p = -lim;
            v = v.max(0.0);
        }
        self.position = p;
        self.rate = v;
        p
    }

    /// Current position, rad.
    pub fn position(&self) -> f64 {
        self.position
    }

    /// Current rate, rad/s.
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// The (limited) command held now, rad.
    pub fn command(&self) -> f64 {
        self.command
    }

    /// Puts the servo at rest at `pos` (clamped to the limits; a non-finite value means 0).
    pub fn reset(&mut self, pos: f64) {
        let p = if pos.is_finite() { pos.clamp(-self.position_limit, self.position_limit) } else { 0.0 };
        self.position = p;
        self.command = p;
        self.rate = 0.0;
    }
}

/// x limited to [lo, hi] for finite, ordered bounds: compiles to a max and a min, without
/// `f64::clamp`'s bound check or `f64::max`'s NaN handling.
#[inline(always)]
fn limit(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if x < lo { lo } else { x };
    if x > hi { hi } else { x }
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: f64 = 1e-3;

    fn servo(limit: f64, rate: f64) -> Servo {
        Servo::new(&ActuatorConfig::default(), H, limit, rate, 0.0).unwrap()
    }

    #[test]
    fn small_step_matches_the_analytic_second_order_response() {
        let cfg = ActuatorConfig::default();
        let (w, z) = (cfg.omega_rad_s, cfg.zeta);
        let mut s = servo(1.0, 100.0);
        let a = 0.01;
        let wd = w * (1.0 - z * z).sqrt();
        let phase = z.acos();
        for k in 1..=1000 {
            let p = s.step(a);
            let t = k as f64 * H;
            let want = a * (1.0 - (-z * w * t).exp() / (1.0 - z * z).sqrt() * (wd * t + phase).sin());
            let want_rate = a * w / (1.0 - z * z).sqrt() * (-z * w * t).exp() * (wd * t).sin();
            assert!((p - want).abs() < 1e-14, "t = {t}: {p} vs {want}");
            assert!((s.rate() - want_rate).abs() < 1e-12, "t = {t}: {} vs {want_rate}", s.rate());
        }
    }

    #[test]
    fn at_rest_on_its_command_it_stays_exactly() {
        let mut s = Servo::new(&ActuatorConfig::default(), H, 0.2, 10.0, 0.0123).unwrap();
        for _ in 0..100 {
            assert_eq!(s.step(0.0123), 0.0123);
        }
    }

    #[test]
    fn rate_limit_holds() {
        // Unlimited, a 0.5 rad step peaks near 0.5 · 35 · 0.46 ≈ 8 rad/s; limit it to 2.
        let mut s = servo(1.0, 2.0);
        let mut prev = s.position();
        let mut limited = false;
        for _ in 0..2000 {
            let p = s.step(0.5);
            assert!((p - prev).abs() <= 2.0 * H * (1.0 + 1e-12), "{}", (p - prev) / H);
            assert!(s.rate().abs() <= 2.0);
            limited |= s.rate().abs() == 2.0;
            prev = p;
        }
        assert!(limited, "the limit never engaged");
        assert!((s.position() - 0.5).abs() < 1e-6, "settles on the command: {}", s.position());
    }

    #[test]
    fn position_limit_holds_without_overshoot() {
        let lim = 10f64.to_radians();
        let mut s = servo(lim, 10.0);
        let mut peak = 0.0f64;
        for k in 0..3000 {
            // Beyond the limit, then exactly at it (the linear response would overshoot 4.6 %).
            let cmd = if k < 1500 { 0.5 } else { -lim };
            let p = s.step(cmd);
            assert!(p.abs() <= lim, "{p}");
            peak = peak.max(p.abs());
        }
        assert_eq!(peak, lim);
        assert_eq!(s.position(), -lim);
        assert_eq!(s.rate(), 0.0);
    }

    #[test]
    fn non_finite_command_repeats_the_last_one() {
        let mut s = servo(1.0, 10.0);
        s.step(0.1);
        let before = s.clone();
        let mut a = before.clone();
        let mut b = before;
        assert_eq!(a.step(f64::NAN), b.step(0.1));
        assert_eq!(a.command(), 0.1);
    }

    #[test]
    fn bad_settings_are_refused() {
        let c = ActuatorConfig::default();
        let bad = ActuatorConfig { omega_rad_s: 0.0, ..c };
        let e = Servo::new(&bad, H, 1.0, 1.0, 0.0).unwrap_err().to_string();
        assert!(e.contains("omega_rad_s must be"), "{e}");
        let e =
            Servo::new(&ActuatorConfig { zeta: f64::NAN, ..c }, H, 1.0, 1.0, 0.0).unwrap_err().to_string();
        assert!(e.contains("zeta must be"), "{e}");
        for (h, p, r, want) in
            [(0.0, 1.0, 1.0, "step"), (H, -1.0, 1.0, "position limit"), (H, 1.0, f64::INFINITY, "rate limit")]
        {
            let e = Servo::new(&c, h, p, r, 0.0).unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
    }
}
