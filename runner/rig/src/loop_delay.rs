//! The loop's transport delay measured from the physics (docs/rig-protocol.md §3): the cavitator
//! force follows the cavitator's deflection with no appreciable lag, so the lag of the force
//! samples behind the deflections the flight computer reports (force path minus status path),
//! plus the link's round trip (command path plus status path), is the delay the controller
//! sees (command path plus force path), whichever direction is delayed.
//!
//! [`LagWindow`] keeps the newest samples of both signals in preallocated rings and finds
//! the lag of the highest normalised cross-correlation: all at once for the pre-run probe,
//! a few lags per loop step during the run (no allocation, a bounded amount of work per step),
//! there weighted toward the newest samples so that it follows a changing delay.

/// A lag estimate: how many steps the force lags the reported deflection, and how well.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lag {
    /// Force path minus status path, steps (negative: the status comes later than the force).
    pub steps: i64,
    /// How well the force follows the deflection at that lag: the normalised cross-correlation's
    /// magnitude (the force may fall with the deflection) without a known gain; with one, the
    /// share of the force's variance the deflection explains (R²).
    pub rho: f64,
    /// The deflection's standard deviation over the window at that lag, rad (how much it was excited).
    pub excitation: f64,
    /// The force per deflection at that lag, N/rad (the regression slope).
    pub gain: f64,
    /// How much better that lag fits than the baseline lag (the probe's; 0 without one): the
    /// residual the move removes over the residual left, (SSR(baseline) − SSR(lag)) / SSR(lag).
    /// A slow deflection fits every lag about as well (a ratio near 0) however large it is.
    pub contrast: f64,
}

/// The contrast a lag must have over the baseline to count as a changed delay: moving to it
/// removes twice the residual it leaves (the baseline's residual is at least three times its).
pub const MIN_CONTRAST: f64 = 2.0;

/// Below this |ρ| the lag is not trusted (the forces did not follow the deflections).
pub const MIN_RHO: f64 = 0.5;

/// Below this deflection standard deviation over the window (0.02°) the lag is not trusted.
pub const MIN_EXCITATION_RAD: f64 = 0.02 * std::f64::consts::PI / 180.0;

impl Lag {
    /// Whether the estimate can be trusted: enough excitation, and a clear correlation.
    pub fn trusted(&self) -> bool {
        self.rho >= MIN_RHO && self.excitation >= MIN_EXCITATION_RAD
    }

    /// Trusted, and clearly better than the baseline lag.
    pub fn departs(&self) -> bool {
        self.trusted() && self.contrast >= MIN_CONTRAST
    }
}

/// The newest `window` force samples paired with the deflections `lag` steps before them,
/// for every lag from `-neg` to `pos`. Both rings are allocated once, at construction.
#[derive(Clone, Debug)]
pub struct LagWindow {
    pos_ring: Box<[f64]>,
    force_ring: Box<[f64]>,
    n: u64,
    window: usize,
    neg: usize,
    pos: usize,
    /// The sweep in progress: the next lag index, the samples its window ends at (frozen for
    /// the sweep, so every lag is scored on the same data), and the best lag so far.
    cursor: usize,
    sweep_n: u64,
    best: Option<(i64, f64)>,
    /// The last finished sweep.
    last: Option<Lag>,
    /// The force per deflection, N/rad, when known (from the probe): the sweep then picks the
    /// lag of the least residual with that gain, which a lag where the deflection barely
    /// moved cannot win by chance as a normalised correlation can.
    gain: Option<f64>,
    /// The lag the contrast is measured against, steps.
    baseline: Option<i64>,
    /// Each window position's weight, oldest first (all 1 unless [`Self::with_recency`]).
    weights: Box<[f64]>,
    /// The force's weighted sums over the sweep's window (the same for every lag): Σw, Σw·f,
    /// Σw·f², about the window's first force.
    force_sums: (f64, f64, f64),
}

/// The sums of one lag over the window.
#[derive(Clone, Copy, Debug)]
struct Sums {
    /// Variances × n of the force and the deflection, covariance × n (n: the weights' sum).
    vf: f64,
    vp: f64,
    c: f64,
    n: f64,
}

impl Sums {
    fn rho(&self) -> f64 {
        if self.vf > 0.0 && self.vp > 0.0 { (self.c / (self.vf * self.vp).sqrt()).abs() } else { 0.0 }
    }

    /// R² of the force explained by `gain` × the deflection.
    fn explained(&self, gain: f64) -> f64 {
        if self.vf > 0.0 { (2.0 * gain * self.c - gain * gain * self.vp) / self.vf } else { 0.0 }
    }

    fn score(&self, gain: Option<f64>) -> f64 {
        gain.map_or_else(|| self.rho(), |g| self.explained(g))
    }

    /// The share of the force's variance left unexplained: SSR / variance (the slope fitted
    /// without a known gain).
    fn residual(&self, gain: Option<f64>) -> f64 {
        gain.map_or_else(|| 1.0 - self.rho() * self.rho(), |g| 1.0 - self.explained(g))
    }
}

impl LagWindow {
    /// A window of `window` samples searching lags `-neg..=pos` steps.
    pub fn new(window: usize, neg: usize, pos: usize) -> Self {
        // Room for the window, every lag, and the samples that arrive during a sweep.
        let cap = window.max(2) + 2 * (neg + pos + 1);
        Self {
            pos_ring: vec![0.0; cap].into_boxed_slice(),
            force_ring: vec![0.0; cap].into_boxed_slice(),
            n: 0,
            window: window.max(2),
            neg,
            pos,
            cursor: 0,
            sweep_n: 0,
            best: None,
            last: None,
            gain: None,
            baseline: None,
            weights: vec![1.0; window.max(2)].into_boxed_slice(),
            force_sums: (0.0, 0.0, 0.0),
        }
    }

    /// Weights the window toward its newest samples: a sample `k` steps older than the newest
    /// counts exp(−k / `tau_steps`), so the estimate follows a changing delay by about
    /// `tau_steps` rather than half the window (docs/rig-protocol.md §3).
    pub fn with_recency(mut self, tau_steps: f64) -> Self {
        let w = self.weights.len();
        for (i, v) in self.weights.iter_mut().enumerate() {
            *v = (-((w - 1 - i) as f64) / tau_steps).exp();
        }
        self
    }

    /// The lag (steps, from the probe) each sweep's best is compared with.
    pub fn with_baseline(mut self, lag: i64) -> Self {
        self.baseline = Some(lag.clamp(-(self.neg as i64), self.pos as i64));
        self
    }

    /// From now on, the sweep fits the force with this gain (N/rad, from the probe).
    pub fn with_gain(mut self, gain: f64) -> Self {
        self.gain = gain.is_finite().then_some(gain);
        self
    }

    /// One step's reported deflection (rad) and force (N). Non-finite values are never pushed
    /// (the backend trips on them first).
    #[inline]
    pub fn push(&mut self, deflection: f64, force: f64) {
        let i = (self.n % self.pos_ring.len() as u64) as usize;
        self.pos_ring[i] = deflection;
        self.force_ring[i] = force;
        self.n += 1;
    }

    /// Whether the window is full (an estimate is possible).
    pub fn full(&self) -> bool {
        self.n >= (self.window + self.neg + self.pos + 1) as u64
    }

    #[inline]
    fn at(ring: &[f64], k: u64) -> f64 {
        ring[(k % ring.len() as u64) as usize]
    }

    /// The window's first force index (the forces' window ends `neg` steps before the newest
    /// sample of the sweep, so every lag has its pair).
    fn first(&self) -> u64 {
        self.sweep_n - self.neg as u64 - self.window as u64
    }

    /// The force's weighted sums over the sweep's window, once per sweep.
    fn sum_force(&mut self) {
        let first = self.first();
        let f0 = Self::at(&self.force_ring, first);
        let cap = self.force_ring.len();
        let mut i = (first % cap as u64) as usize;
        let (mut sw, mut sf, mut sff) = (0.0, 0.0, 0.0);
        for &wk in self.weights.iter() {
            let f = self.force_ring[i] - f0;
            i = if i + 1 == cap { 0 } else { i + 1 };
            let wf = wk * f;
            sw += wk;
            sf += wf;
            sff += wf * f;
        }
        self.force_sums = (sw, sf, sff);
    }

    /// The weighted sums at lag `lag` steps over the sweep's window ([`Self::sum_force`] first).
    fn sums(&self, lag: i64) -> Sums {
        let first = self.first();
        let (f0, p0) = (Self::at(&self.force_ring, first), Self::at(&self.pos_ring, first));
        let (mut sp, mut spp, mut sfp) = (0.0, 0.0, 0.0);
        let cap = self.pos_ring.len();
        // Ring indices stepped with a wrap, not a division per sample.
        let (mut i, mut j) =
            ((first % cap as u64) as usize, ((first as i64 - lag) as u64 % cap as u64) as usize);
        for &wk in self.weights.iter() {
            let f = self.force_ring[i] - f0;
            let p = self.pos_ring[j] - p0;
            i = if i + 1 == cap { 0 } else { i + 1 };
            j = if j + 1 == cap { 0 } else { j + 1 };
            let wp = wk * p;
            sp += wp;
            spp += wp * p;
            sfp += wp * f;
        }
        let (n, sf, sff) = self.force_sums;
        Sums { vf: sff - sf * sf / n, vp: (spp - sp * sp / n).max(0.0), c: sfp - sf * sp / n, n }
    }

    fn lags(&self) -> usize {
        self.neg + self.pos + 1
    }

    /// Evaluates up to `budget` lags of the sweep in progress; returns the estimate when a
    /// sweep finishes. Bounded work per call: `budget` × `window` multiply-adds.
    #[inline]
    pub fn advance(&mut self, budget: usize) -> Option<Lag> {
        if !self.full() {
            return None;
        }
        if self.cursor == 0 {
            self.sweep_n = self.n;
            self.sum_force();
        }
        let stop = (self.cursor + budget.max(1)).min(self.lags());
        for j in self.cursor..stop {
            let lag = j as i64 - self.neg as i64;
            let score = self.sums(lag).score(self.gain);
            if self.best.is_none_or(|(_, b)| score > b) {
                self.best = Some((lag, score));
            }
        }
        self.cursor = stop;
        if self.cursor < self.lags() {
            return None;
        }
        self.cursor = 0;
        let (steps, rho) = self.best.take()?;
        let s = self.sums(steps);
        let gain = if s.vp > 0.0 { s.c / s.vp } else { 0.0 };
        let left = s.residual(self.gain).max(1e-12);
        let contrast = self.baseline.map_or(0.0, |b| (self.sums(b).residual(self.gain) - left) / left);
        self.last = Some(Lag { steps, rho, excitation: (s.vp / s.n).sqrt(), gain, contrast });
        self.last
    }

    /// A whole sweep at once (the probe, before the run).
    pub fn estimate(&mut self) -> Option<Lag> {
        self.cursor = 0;
        self.best = None;
        self.advance(usize::MAX)
    }

    /// The last finished sweep's estimate.
    pub fn last(&self) -> Option<Lag> {
        self.last
    }
}

/// The probe maneuver before a rig run (docs/rig-protocol.md §7): a cavitator doublet about
/// neutral, +A then −A for `hold_s` each, its edges ramped at half the rig's rate limit (and
/// no faster than A in 10 ms), then neutral; deflection offsets from neutral, rad.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Doublet {
    pub amplitude: f64,
    pub hold_s: f64,
    /// Ramp time of one amplitude, s.
    pub ramp_s: f64,
}

impl Doublet {
    pub fn new(amplitude: f64, hold_s: f64, max_rate: f64) -> Self {
        let rate = (0.5 * max_rate).min(amplitude / 0.01);
        Self { amplitude, hold_s, ramp_s: amplitude / rate }
    }

    /// How long the doublet moves, s (ramp, hold, double ramp, hold, ramp).
    pub fn duration_s(&self) -> f64 {
        4.0 * self.ramp_s + 2.0 * self.hold_s
    }

    /// The offset from neutral at `t` s after the doublet starts (0 before and after).
    pub fn at(&self, t: f64) -> f64 {
        let (a, r, h) = (self.amplitude, self.ramp_s, self.hold_s);
        let edges = [0.0, r, r + h, 3.0 * r + h, 3.0 * r + 2.0 * h, 4.0 * r + 2.0 * h];
        let lerp = |t0: f64, t1: f64, v0: f64, v1: f64| v0 + (v1 - v0) * ((t - t0) / (t1 - t0));
        if t <= edges[0] || t >= edges[5] {
            0.0
        } else if t < edges[1] {
            lerp(edges[0], edges[1], 0.0, a)
        } else if t < edges[2] {
            a
        } else if t < edges[3] {
            lerp(edges[2], edges[3], a, -a)
        } else if t < edges[4] {
            -a
        } else {
            lerp(edges[4], edges[5], -a, 0.0)
        }
    }
}

/// What the pre-run probe measured of the loop's transport delay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProbeReport {
    /// The force samples' lag behind the reported deflections, ms (force path − status path).
    pub lag_ms: f64,
    /// The lowest link round trip during the probe, ms (command path + status path).
    pub rtt_ms: f64,
    /// |ρ| of the force with the deflection at that lag.
    pub rho: f64,
    /// The deflection's standard deviation over the window, degrees.
    pub excitation_deg: f64,
    /// The force per deflection at that lag, N/rad (the run's estimate fits with it).
    pub gain: f64,
    /// The largest lag searched, ms (a lag at it means "at least").
    pub max_lag_ms: f64,
    /// The longest the host held a signal back during the probe (a record's age, or a status's
    /// beyond its usual spacing), ms, and the most a trusted probe allows (half `stale_ms`): a
    /// held force reads as that much more lag, a held deflection as that much less.
    pub held_ms: f64,
    pub hold_limit_ms: f64,
}

impl ProbeReport {
    /// The loop's transport delay: command path + force path, ms.
    pub fn delay_ms(&self) -> f64 {
        self.lag_ms + self.rtt_ms
    }

    /// Whether a signal was held back longer than a trusted probe allows (the gate probes again).
    pub fn held(&self) -> bool {
        self.held_ms > self.hold_limit_ms
    }
}

impl std::fmt::Display for ProbeReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let at_least = if self.lag_ms >= self.max_lag_ms { "at least " } else { "" };
        write!(
            f,
            "loop transport delay {at_least}{:.1} ms (the forces {at_least}{:.1} ms behind the reported deflections, \
             |ρ| = {:.2} over a deflection of {:.3}° rms, + link round trip {:.2} ms)",
            self.delay_ms(),
            self.lag_ms,
            self.rho,
            self.excitation_deg,
            self.rtt_ms
        )?;
        if self.held() {
            write!(f, " (the host held a signal back {:.1} ms)", self.held_ms)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::noise::Rng;

    /// A force that follows a doublet deflection `lag` steps later, with noise: the sweep finds the lag.
    #[test]
    fn the_sweep_finds_a_force_lag_in_either_direction() {
        for lag in [-30i64, 0, 7, 60, 140] {
            let d = Doublet::new(0.0175, 0.1, 1000f64.to_radians());
            let mut w = LagWindow::new(700, 45, 250);
            let mut rng = Rng::new(3);
            let n = 1000i64;
            let p = |k: i64| d.at((k - 300) as f64 * 1e-3);
            for k in 0..n {
                w.push(p(k), 40.0 * p(k - lag) + 0.05 * rng.normal() + 3.0);
            }
            let e = w.estimate().expect("an estimate");
            assert_eq!(e.steps, lag, "{e:?}");
            assert!(e.trusted(), "{e:?}");
        }
    }

    /// Noise alone (no deflection) is never trusted; per-step sweeps give the same answer as one sweep.
    #[test]
    fn noise_is_not_trusted_and_stepwise_sweeps_agree() {
        let mut w = LagWindow::new(500, 45, 250);
        let mut rng = Rng::new(5);
        for _ in 0..1000 {
            w.push(0.0, rng.normal());
        }
        assert!(!w.estimate().unwrap().trusted());
        let d = Doublet::new(0.0175, 0.1, 1000f64.to_radians());
        let mut w = LagWindow::new(500, 45, 250);
        let mut got = Vec::new();
        for k in 0..3000i64 {
            let p = d.at(((k % 900) - 200) as f64 * 1e-3);
            let q = d.at(((k % 900) - 220) as f64 * 1e-3);
            w.push(p, -20.0 * q + 0.02 * rng.normal());
            if let Some(e) = w.advance(16).filter(Lag::trusted) {
                got.push(e.steps);
            }
        }
        assert!(got.len() > 10 && got.iter().all(|&s| s == 20), "{got:?}");
    }

    /// A step entering the window's end: with the probe's gain the least-residual lag is the
    /// true one at every point of the transient, where the deflection moved at all.
    #[test]
    fn with_a_known_gain_a_transient_at_the_window_edge_reads_its_true_lag() {
        let mut rng = Rng::new(9);
        let step = |k: i64| if k < 1000 { 0.0 } else { 0.02 * (1.0 - (-((k - 1000) as f64) / 30.0).exp()) };
        let mut w = LagWindow::new(500, 45, 250).with_gain(-30.0);
        for k in 0..1400i64 {
            w.push(step(k) + 1e-4 * rng.normal(), -30.0 * step(k - 5) + 0.05 * rng.normal());
            if k > 1100
                && let Some(e) = w.estimate().filter(Lag::trusted)
            {
                assert!((e.steps - 5).abs() <= 2, "at {k}: {e:?}");
                assert!((e.gain + 30.0).abs() < 5.0, "{e:?}");
            }
        }
    }

    /// A delay that changed a quarter of a window ago: the plain window reads nearer the older
    /// lag (three quarters of its samples), the window weighted toward its newest samples the new one.
    #[test]
    fn a_window_weighted_toward_recent_samples_follows_a_changed_lag() {
        let p = |k: i64| {
            let k = k as f64;
            (std::f64::consts::TAU * k / 173.0).sin() + 0.5 * (std::f64::consts::TAU * k / 61.0).sin()
        };
        let (window, neg, pos) = (400usize, 10usize, 60usize);
        let n = 1000i64;
        let change = n - 1 - neg as i64 - window as i64 / 4;
        let lag = |k: i64| if k < change { 5 } else { 20 };
        let fly = |mut w: LagWindow| {
            for k in 0..n {
                w.push(p(k), 3.0 * p(k - lag(k)));
            }
            w.estimate().expect("an estimate")
        };
        let plain = fly(LagWindow::new(window, neg, pos));
        let recent = fly(LagWindow::new(window, neg, pos).with_recency(25.0));
        assert!((5..12).contains(&plain.steps), "{plain:?}");
        assert!((18..=20).contains(&recent.steps), "{recent:?}");
        assert!(recent.trusted() && (recent.gain - 3.0).abs() < 0.3, "{recent:?}");
    }

    #[test]
    fn the_doublet_respects_half_the_rate_limit() {
        let d = Doublet::new(0.0175, 0.1, 5f64.to_radians());
        let mut last = 0.0;
        for k in 1..=(d.duration_s() / 1e-3) as usize + 10 {
            let v = d.at(k as f64 * 1e-3);
            assert!((v - last).abs() / 1e-3 <= 2.5f64.to_radians() + 1e-9, "{k}");
            last = v;
        }
        assert_eq!(d.at(d.duration_s() + 0.01), 0.0);
        assert!((d.at(d.ramp_s + 0.05) - 0.0175).abs() < 1e-12);
    }
}
