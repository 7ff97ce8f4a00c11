//! Seeded randomness for the simulated transducer (docs/model.md §8): our own xoshiro256++
//! generator (so a seed gives the same run forever), a ziggurat standard normal, and
//! band-limited Gaussian noise with an exactly known stationary RMS.

use crate::error::{Result, config_err};
use nalgebra::{Matrix4, Vector4};
use std::f64::consts::{PI, SQRT_2};
use std::sync::OnceLock;

/// SplitMix64 (Steele, Lea, Flood 2014): expands a 64-bit seed into generator state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next 64-bit output.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

/// xoshiro256++ (Blackman & Vigna 2019) with a ziggurat normal sampler: fast, 2^256 − 1
/// period, and implemented here so its stream never changes under a dependency upgrade.
#[derive(Clone)]
pub struct Rng {
    s: [u64; 4],
    zig: &'static Ziggurat,
}

impl std::fmt::Debug for Rng {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rng").field("s", &self.s).finish()
    }
}

/// 2^-53: turns the top 53 bits of a word into a double in [0, 1).
const TO_UNIT: f64 = 1.0 / (1u64 << 53) as f64;

impl Rng {
    /// A generator seeded through SplitMix64, as the xoshiro authors recommend.
    pub fn new(seed: u64) -> Self {
        let mut sm = SplitMix64(seed);
        let s = [sm.next_u64(), sm.next_u64(), sm.next_u64(), sm.next_u64()];
        Self::from_state(s)
    }

    /// A generator with the raw state `s` (all zero is replaced by the seed-0 state).
    pub fn from_state(s: [u64; 4]) -> Self {
        if s == [0; 4] {
            return Self::new(0);
        }
        Self { s, zig: Ziggurat::get() }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1), 53 bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * TO_UNIT
    }

    /// Uniform in the open interval (0, 1): safe for logarithms.
    #[inline]
    pub fn uniform_open(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) * TO_UNIT
    }

    /// Advances the state by 2^128 steps: successive jumps give non-overlapping streams.
    pub fn jump(&mut self) {
        const JUMP: [u64; 4] =
            [0x180e_c6d3_3cfd_0aba, 0xd5a6_1266_f0c9_392c, 0xa958_2618_e03f_c9aa, 0x39ab_dc45_29b1_661c];
        let mut acc = [0u64; 4];
        for word in JUMP {
            for bit in 0..64 {
                if word & (1u64 << bit) != 0 {
                    for (a, s) in acc.iter_mut().zip(self.s) {
                        *a ^= s;
                    }
                }
                self.next_u64();
            }
        }
        self.s = acc;
    }

    /// A copy of this generator moved to an independent stream; `self` jumps past it.
    pub fn split(&mut self) -> Rng {
        let out = self.clone();
        self.jump();
        out
    }

    /// A standard normal sample (ziggurat of Marsaglia & Tsang, 256 layers, one
    /// 64-bit word per try: 8 bits pick the layer, 1 the sign, 53 the abscissa).
    /// The rectangle test, taken 98.8 % of the time, is inlined; the rest is out of line.
    #[inline]
    pub fn normal(&mut self) -> f64 {
        let bits = self.next_u64();
        let (x, i) = self.zig.abscissa(bits);
        if x < self.zig.x[i + 1] {
            return with_sign(x, bits);
        }
        self.normal_edge(bits)
    }

    /// The ziggurat's rare cases: the base strip's tail and the wedges, with retries.
    #[cold]
    #[inline(never)]
    fn normal_edge(&mut self, mut bits: u64) -> f64 {
        let z = self.zig;
        loop {
            let (x, i) = z.abscissa(bits);
            if x < z.x[i + 1] {
                return with_sign(x, bits);
            }
            if i == 0 {
                return with_sign(self.normal_tail(z.x[1]), bits);
            }
            // Wedge: accept under the density, y uniform between the layer's edges.
            let y = z.f[i] + (z.f[i + 1] - z.f[i]) * self.uniform();
            if y < (-0.5 * x * x).exp() {
                return with_sign(x, bits);
            }
            bits = self.next_u64();
        }
    }

    /// Marsaglia's exact sampler of the normal tail beyond `r`.
    #[cold]
    fn normal_tail(&mut self, r: f64) -> f64 {
        loop {
            let x = -self.uniform_open().ln() / r;
            let y = -self.uniform_open().ln();
            if 2.0 * y >= x * x {
                return r + x;
            }
        }
    }
}

/// The ziggurat's layer table for the unnormalised density f(x) = exp(−x²/2):
/// x[i] the right edge of layer i (x[0] the base strip's pseudo-width), f[i] = f(x[i]).
struct Ziggurat {
    x: [f64; 257],
    f: [f64; 257],
}

/// Start of the tail for 256 layers (Marsaglia & Tsang 2000).
const ZIG_R: f64 = 3.654_152_885_361_009;
/// Area of each layer, R f(R) + ∫_R^∞ f(x) dx (checked by a test).
const ZIG_V: f64 = 0.004_928_673_233_974_658;

/// Bit 8 of the word becomes the sign bit of `x` (branch-free: the sign is a coin toss).
#[inline(always)]
fn with_sign(x: f64, bits: u64) -> f64 {
    f64::from_bits(x.to_bits() ^ ((bits & 0x100) << 55))
}

impl Ziggurat {
    /// Layer i (low 8 bits) and abscissa x in [0, x[i]) (top 53 bits) of a random word.
    #[inline(always)]
    fn abscissa(&self, bits: u64) -> (f64, usize) {
        let i = (bits & 0xff) as usize;
        ((bits >> 11) as f64 * TO_UNIT * self.x[i], i)
    }

    fn get() -> &'static Ziggurat {
        static TABLE: OnceLock<Ziggurat> = OnceLock::new();
        TABLE.get_or_init(Ziggurat::build)
    }

    fn build() -> Ziggurat {
        let f = |x: f64| (-0.5 * x * x).exp();
        let mut x = [0.0; 257];
        x[0] = ZIG_V / f(ZIG_R);
        x[1] = ZIG_R;
        for i in 1..255 {
            x[i + 1] = (-2.0 * (ZIG_V / x[i] + f(x[i])).ln()).sqrt();
        }
        x[256] = 0.0;
        let mut fx = [0.0; 257];
        for (fi, xi) in fx.iter_mut().zip(x) {
            *fi = f(xi);
        }
        Ziggurat { x, f: fx }
    }
}

/// A biquad section in transposed direct form II: y = (b0 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²) x.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Biquad {
    pub b: [f64; 3],
    pub a: [f64; 2],
    s: [f64; 2],
}

impl Biquad {
    /// Second-order Butterworth low-pass at `fc_hz` (bilinear transform, prewarped) at step `h`.
    pub fn butterworth_low_pass(fc_hz: f64, h: f64) -> Self {
        let k = (PI * fc_hz * h).tan();
        let n = 1.0 / (1.0 + SQRT_2 * k + k * k);
        let b0 = k * k * n;
        Self::new([b0, 2.0 * b0, b0], [2.0 * (k * k - 1.0) * n, (1.0 - SQRT_2 * k + k * k) * n])
    }

    /// Second-order Butterworth high-pass at `fc_hz` (bilinear transform, prewarped) at step `h`.
    pub fn butterworth_high_pass(fc_hz: f64, h: f64) -> Self {
        let k = (PI * fc_hz * h).tan();
        let n = 1.0 / (1.0 + SQRT_2 * k + k * k);
        Self::new([n, -2.0 * n, n], [2.0 * (k * k - 1.0) * n, (1.0 - SQRT_2 * k + k * k) * n])
    }

    /// A section with the given coefficients and zero state.
    pub fn new(b: [f64; 3], a: [f64; 2]) -> Self {
        Self { b, a, s: [0.0; 2] }
    }

    /// Filters one sample.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.s[0];
        self.s[0] = self.b[1] * x - self.a[0] * y + self.s[1];
        self.s[1] = self.b[2] * x - self.a[1] * y;
        y
    }

    /// State-space form (A, B, C, D) of the section, in the coordinates of its state.
    fn state_space(&self) -> ([[f64; 2]; 2], [f64; 2], f64) {
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        ([[-a1, 1.0], [-a2, 0.0]], [b1 - a1 * b0, b2 - a2 * b0], b0)
    }
}

/// White Gaussian noise through a Butterworth band-pass (2nd-order high-pass at f_lo,
/// 2nd-order low-pass at f_hi), scaled to an exact stationary RMS and started in its
/// stationary distribution: the unmodelled hydrodynamic force of docs/model.md §8.
#[derive(Clone, Debug)]
pub struct BandNoise {
    rng: Rng,
    hp: Biquad,
    lp: Biquad,
    scale: f64,
    rms: f64,
}

impl BandNoise {
    /// Noise of stationary RMS `rms` in the band `band_hz` = [f_lo, f_hi] at step `step_s`,
    /// drawing from `rng`. Needs 0 < f_lo < f_hi < 1/(2 step_s) and a finite rms ≥ 0.
    pub fn new(rms: f64, band_hz: [f64; 2], step_s: f64, mut rng: Rng) -> Result<Self> {
        let [lo, hi] = band_hz;
        if !(step_s.is_finite() && step_s > 0.0) {
            return Err(config_err(format!("band noise: step must be a finite number > 0 s, got {step_s}")));
        }
        if !(rms.is_finite() && rms >= 0.0) {
            return Err(config_err(format!("band noise: rms must be a finite number >= 0, got {rms}")));
        }
        let nyquist = 0.5 / step_s;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi && hi < nyquist) {
            return Err(config_err(format!(
                "band noise: band [{lo}, {hi}] Hz must satisfy 0 < low < high < Nyquist ({nyquist} Hz)"
            )));
        }
        let mut hp = Biquad::butterworth_high_pass(lo, step_s);
        let mut lp = Biquad::butterworth_low_pass(hi, step_s);
        let (a, b, c, d) = cascade(&hp, &lp);
        let p = stationary_covariance(&a, &b).ok_or_else(|| {
            config_err(format!("band noise: band [{lo}, {hi}] Hz is too narrow for step {step_s} s"))
        })?;
        let var = (c.transpose() * p * c)[0] + d * d;
        if !(var.is_finite() && var > 0.0) {
            return Err(config_err(format!(
                "band noise: band [{lo}, {hi}] Hz passes no power at step {step_s} s"
            )));
        }
        // Start in the stationary distribution, so the RMS holds from the first sample.
        if let Some(l) = p.cholesky() {
            let z = Vector4::from_fn(|_, _| rng.normal());
            let s0 = l.l() * z;
            hp.s = [s0[0], s0[1]];
            lp.s = [s0[2], s0[3]];
        }
        Ok(Self { rng, hp, lp, scale: rms / var.sqrt(), rms })
    }

    /// The next sample.
    #[inline]
    pub fn step(&mut self) -> f64 {
        let w = self.rng.normal();
        self.scale * self.lp.step(self.hp.step(w))
    }

    /// The configured stationary RMS.
    pub fn rms(&self) -> f64 {
        self.rms
    }
}

/// State space of high-pass → low-pass, state [hp.s; lp.s]: (A, B, C, D).
fn cascade(hp: &Biquad, lp: &Biquad) -> (Matrix4<f64>, Vector4<f64>, Vector4<f64>, f64) {
    let (a1, b1, d1) = hp.state_space();
    let (a2, b2, d2) = lp.state_space();
    // y1 = s1 + d1 x (C1 = [1, 0]); r' = A2 r + B2 y1; y = r1 + d2 y1.
    #[rustfmt::skip]
    let a = Matrix4::new(
        a1[0][0], a1[0][1], 0.0, 0.0,
        a1[1][0], a1[1][1], 0.0, 0.0,
        b2[0],    0.0,      a2[0][0], a2[0][1],
        b2[1],    0.0,      a2[1][0], a2[1][1],
    );
    let b = Vector4::new(b1[0], b1[1], b2[0] * d1, b2[1] * d1);
    let c = Vector4::new(d2, 0.0, 1.0, 0.0);
    (a, b, c, d2 * d1)
}

/// The solution P of the discrete Lyapunov equation P = A P Aᵀ + B Bᵀ by doubling
/// (P = Σ A^k B Bᵀ A^kᵀ, 2^n terms after n rounds); `None` if A is not stable enough.
fn stationary_covariance(a: &Matrix4<f64>, b: &Vector4<f64>) -> Option<Matrix4<f64>> {
    let mut p = b * b.transpose();
    let mut ak = *a;
    for _ in 0..128 {
        p += ak * p * ak.transpose();
        ak = ak * ak;
        if ak.amax() < 1e-30 {
            return p.iter().all(|v| v.is_finite()).then_some(p);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xoshiro_matches_the_reference_vector() {
        // Published outputs of xoshiro256plusplus.c from state {1, 2, 3, 4}.
        let mut r = Rng::from_state([1, 2, 3, 4]);
        let want = [41943041, 58720359, 3588806011781223, 3591011842654386, 9228616714210784205];
        for w in want {
            assert_eq!(r.next_u64(), w);
        }
    }

    #[test]
    fn splitmix_matches_the_reference_vector() {
        let mut s = SplitMix64(1234567);
        for w in [6457827717110365317, 3203168211198807973, 9817491932198370423] {
            assert_eq!(s.next_u64(), w);
        }
    }

    #[test]
    fn jumped_streams_differ_and_are_reproducible() {
        let mut a = Rng::new(7);
        let mut b = a.split();
        let mut a2 = Rng::new(7);
        let mut b2 = a2.split();
        for _ in 0..100 {
            let (x, y) = (a.next_u64(), b.next_u64());
            assert_ne!(x, y);
            assert_eq!((x, y), (a2.next_u64(), b2.next_u64()));
        }
    }

    #[test]
    fn ziggurat_table_closes_at_the_top() {
        let z = Ziggurat::get();
        let f = |x: f64| (-0.5 * x * x).exp();
        // Top layer has the same area V: x[255] (1 − f(x[255])) = V.
        assert!((z.x[255] * (1.0 - f(z.x[255])) / ZIG_V - 1.0).abs() < 1e-9, "{}", z.x[255]);
        assert!(z.x.windows(2).all(|w| w[0] > w[1]));
        // V = R f(R) + ∫_R^∞ f by Simpson's rule on [R, R + 12].
        let (n, len) = (20_000, 12.0);
        let hq = len / n as f64;
        let mut s = f(ZIG_R) + f(ZIG_R + len);
        for k in 1..n {
            s += if k % 2 == 1 { 4.0 } else { 2.0 } * f(ZIG_R + k as f64 * hq);
        }
        let v = ZIG_R * f(ZIG_R) + s * hq / 3.0;
        assert!((v / ZIG_V - 1.0).abs() < 1e-12, "{v}");
    }

    #[test]
    fn normal_has_the_right_moments_and_tails() {
        let mut r = Rng::new(42);
        let n = 2_000_000;
        let (mut m1, mut m2, mut m4, mut beyond3, mut beyond_r) = (0.0, 0.0, 0.0, 0usize, 0usize);
        for _ in 0..n {
            let x = r.normal();
            m1 += x;
            m2 += x * x;
            m4 += x * x * x * x;
            beyond3 += usize::from(x.abs() > 3.0);
            beyond_r += usize::from(x.abs() > ZIG_R);
        }
        let nf = n as f64;
        let (mean, var, kurt) = (m1 / nf, m2 / nf, m4 / nf / (m2 / nf).powi(2));
        assert!(mean.abs() < 3e-3, "mean {mean}");
        assert!((var - 1.0).abs() < 4e-3, "var {var}");
        assert!((kurt - 3.0).abs() < 0.03, "kurtosis {kurt}");
        // P(|x| > 3) = 0.0026998, P(|x| > R) = 2.58e-4.
        let p3 = beyond3 as f64 / nf;
        assert!((p3 / 0.0026998 - 1.0).abs() < 0.05, "{p3}");
        let pr = beyond_r as f64 / nf;
        assert!((pr / 2.58e-4 - 1.0).abs() < 0.1, "{pr}");
    }

    fn noise(seed: u64) -> BandNoise {
        BandNoise::new(0.05, [3.0, 15.0], 1e-3, Rng::new(seed)).unwrap()
    }

    fn variance(x: &[f64]) -> f64 {
        x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64
    }

    #[test]
    fn band_noise_has_the_configured_rms() {
        let mut n = noise(1);
        let x: Vec<f64> = (0..600_000).map(|_| n.step()).collect();
        let rms = variance(&x).sqrt();
        assert!((rms / 0.05 - 1.0).abs() < 0.03, "{rms}");
        // Stationary from the start: the first 2 s (a few hundred correlation times) already agree.
        let early = variance(&x[..2000]).sqrt();
        assert!((early / 0.05 - 1.0).abs() < 0.25, "{early}");
    }

    #[test]
    fn lyapunov_variance_matches_the_impulse_energy() {
        let hp = Biquad::butterworth_high_pass(3.0, 1e-3);
        let lp = Biquad::butterworth_low_pass(15.0, 1e-3);
        let (a, b, c, d) = cascade(&hp, &lp);
        let p = stationary_covariance(&a, &b).unwrap();
        let var = (c.transpose() * p * c)[0] + d * d;
        let (mut h1, mut h2) = (hp, lp);
        let mut energy = 0.0;
        for k in 0..20_000 {
            let y = h2.step(h1.step(if k == 0 { 1.0 } else { 0.0 }));
            energy += y * y;
        }
        assert!((energy / var - 1.0).abs() < 1e-10, "{energy} vs {var}");
    }

    #[test]
    fn band_noise_power_is_mostly_inside_the_band() {
        let mut n = noise(2);
        let x: Vec<f64> = (0..400_000).map(|_| n.step()).collect();
        let total = variance(&x);
        let mut lp = Biquad::butterworth_low_pass(1.0, 1e-3);
        let below: Vec<f64> = x.iter().map(|&v| lp.step(v)).collect();
        let mut hp = Biquad::butterworth_high_pass(30.0, 1e-3);
        let above: Vec<f64> = x.iter().map(|&v| hp.step(v)).collect();
        let (fb, fa) = (variance(&below[5000..]) / total, variance(&above[5000..]) / total);
        // Exact fractions for these 2nd-order filters (frequency-response integral): 0.21 % and 8.2 %.
        assert!(fb < 0.005, "below 1 Hz: {fb}");
        assert!(fa < 0.1, "above 30 Hz: {fa}");
    }

    #[test]
    fn band_noise_is_deterministic_per_seed() {
        let (mut a, mut b, mut c) = (noise(9), noise(9), noise(10));
        let mut differ = 0;
        for _ in 0..10_000 {
            let (x, y, z) = (a.step(), b.step(), c.step());
            assert_eq!(x.to_bits(), y.to_bits());
            differ += usize::from(x != z);
        }
        assert!(differ > 9_900);
    }

    #[test]
    fn bad_band_noise_settings_are_refused() {
        let r = || Rng::new(0);
        let cases = [
            (BandNoise::new(-1.0, [3.0, 15.0], 1e-3, r()), "rms must be"),
            (BandNoise::new(f64::NAN, [3.0, 15.0], 1e-3, r()), "rms must be"),
            (BandNoise::new(0.1, [15.0, 3.0], 1e-3, r()), "0 < low < high < Nyquist"),
            (BandNoise::new(0.1, [0.0, 3.0], 1e-3, r()), "0 < low < high < Nyquist"),
            (BandNoise::new(0.1, [3.0, 500.0], 1e-3, r()), "Nyquist (500 Hz)"),
            (BandNoise::new(0.1, [3.0, 15.0], 0.0, r()), "step must be"),
        ];
        for (res, want) in cases {
            let e = res.unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
        let mut zero = BandNoise::new(0.0, [3.0, 15.0], 1e-3, r()).unwrap();
        assert_eq!(zero.step(), 0.0);
    }
}
