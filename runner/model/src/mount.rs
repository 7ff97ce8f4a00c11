//! The transducer's data in body and sensor axes (docs/model.md §6): raw counts, the wrench,
//! the surfaces' z-forces, the mount that converts between them, and the gust setting.

use crate::vehicle::Vehicle;
use nalgebra::{Matrix3, Vector3};

/// One raw transducer record: Fx, Fy, Fz, Tx, Ty, Tz in counts, sensor axes.
pub type Counts = [i32; 6];

/// A force and torque in body axes: N and N m.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Wrench {
    pub force: Vector3<f64>,
    pub torque: Vector3<f64>,
}

/// The z-forces of the two surfaces recovered from the transducer, N.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SurfaceForces {
    pub cav: f64,
    pub fin: f64,
}

/// Geometry and scaling of the mounted transducer (docs/model.md §6), copied out of the vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mount {
    /// Transducer centre → cavitator c.p., forward, m.
    pub l_cav: f64,
    /// Transducer centre → fin c.p., forward, m.
    pub l_fin: f64,
    pub counts_per_force: f64,
    pub counts_per_torque: f64,
    /// body = sensor_to_body · sensor.
    pub sensor_to_body: Matrix3<f64>,
}

impl Mount {
    /// The mount configured for `vehicle`.
    pub fn of(vehicle: &Vehicle) -> Self {
        let c = &vehicle.config;
        Self {
            l_cav: c.l_cav,
            l_fin: c.l_fin,
            counts_per_force: c.counts_per_force,
            counts_per_torque: c.counts_per_torque,
            sensor_to_body: vehicle.sensor_to_body,
        }
    }

    /// Raw counts → body-axis wrench (before tare).
    #[inline]
    pub fn to_body(&self, c: &Counts) -> Wrench {
        let f = Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64) / self.counts_per_force;
        let t = Vector3::new(c[3] as f64, c[4] as f64, c[5] as f64) / self.counts_per_torque;
        Wrench { force: self.sensor_to_body * f, torque: self.sensor_to_body * t }
    }

    /// Body-axis wrench → counts in sensor axes, rounded to the nearest count and saturated
    /// at the i32 range (what a real sensor's ADC does).
    #[inline]
    pub fn to_counts(&self, w: &Wrench) -> Counts {
        let f = self.sensor_to_body.transpose() * w.force * self.counts_per_force;
        let t = self.sensor_to_body.transpose() * w.torque * self.counts_per_torque;
        let q = nearest_count;
        [q(f.x), q(f.y), q(f.z), q(t.x), q(t.y), q(t.z)]
    }

    /// Splits the tared z-force and pitch moment into the surfaces' z-forces (eq. 16).
    #[inline]
    pub fn split(&self, w: &Wrench) -> SurfaceForces {
        let (fz, my) = (w.force.z, w.torque.y);
        let span = self.l_cav - self.l_fin;
        SurfaceForces { cav: (-my - self.l_fin * fz) / span, fin: (my + self.l_cav * fz) / span }
    }

    /// The wrench the surfaces' z-forces put on the transducer: F_zt = Z_c + Z_f,
    /// M_yt = −l_cav Z_c − l_fin Z_f; `fx` is the axial force.
    #[inline]
    pub fn combine(&self, s: &SurfaceForces, fx: f64) -> Wrench {
        Wrench {
            force: Vector3::new(fx, 0.0, s.cav + s.fin),
            torque: Vector3::new(0.0, -self.l_cav * s.cav - self.l_fin * s.fin, 0.0),
        }
    }
}

impl std::ops::Sub for Wrench {
    type Output = Wrench;
    fn sub(self, o: Wrench) -> Wrench {
        Wrench { force: self.force - o.force, torque: self.torque - o.torque }
    }
}

/// The gust generator's setting (docs/model.md §8): flow angle A_g sin(2π f_g (t − t_on) + φ_g)
/// at the fins while on.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Gust {
    pub on: bool,
    /// Amplitude A_g, rad.
    pub amplitude: f64,
    /// Frequency f_g, Hz.
    pub frequency_hz: f64,
    /// Phase φ_g at switch-on, rad (0 on the rig, whose link carries none).
    pub phase_rad: f64,
}

/// `x` rounded half away from zero and saturated at the i32 range, as `f64::round` then a
/// clamp, but without the libm call `round` is on baseline x86-64 (six per loop step).
#[inline]
fn nearest_count(x: f64) -> i32 {
    let x = x.clamp(i32::MIN as f64, i32::MAX as f64);
    // |x| ≤ 2^31: the truncation and the remainder are exact; NaN truncates to 0.
    let whole = x as i64;
    let rest = x - whole as f64;
    // Branch-free: the remainder of a noisy reading is a coin toss a branch would mispredict.
    (whole + i64::from(rest >= 0.5) - i64::from(rest <= -0.5)) as i32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::VehicleConfig;

    #[test]
    fn nearest_count_is_round_then_clamp() {
        let slow = |x: f64| x.round().clamp(i32::MIN as f64, i32::MAX as f64) as i32;
        let mut xs = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            4503599627370495.5,
            2147483646.5,
            2147483647.4,
            2147483647.5,
            -2147483648.5,
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MIN_POSITIVE,
            123456.49999999999,
        ];
        // A deterministic spread of magnitudes and fractions.
        let mut v = 0.123_f64;
        for i in 0..20_000 {
            v = (v * 997.0 + 0.618).fract();
            xs.push((v - 0.5) * 10f64.powi(i % 12));
            xs.push((i as f64 - 10_000.0) / 4.0);
        }
        for x in xs {
            assert_eq!(nearest_count(x), slow(x), "{x:e}");
        }
    }

    fn rotated_mount() -> Mount {
        let mut c = VehicleConfig::preset("tunnel-scale-2015").unwrap();
        // Sensor mounted upside down and turned: body x = sensor y, body y = sensor x, body z = −sensor z.
        c.sensor_axes = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]];
        c.counts_per_force = 2.5e5;
        c.counts_per_torque = 4.0e6;
        Mount::of(&c.build().unwrap())
    }

    #[test]
    fn forces_round_trip_through_counts_and_axes() {
        let m = rotated_mount();
        let want = SurfaceForces { cav: 3.25, fin: -1.75 };
        let counts = m.to_counts(&m.combine(&want, -10.9));
        // The z-force shows on the sensor's −z axis.
        assert_eq!(counts[2], -((3.25f64 - 1.75) * 2.5e5).round() as i32);
        let got = m.split(&m.to_body(&counts));
        assert!((got.cav - want.cav).abs() < 1e-5 && (got.fin - want.fin).abs() < 1e-5, "{got:?}");
        assert!((m.to_body(&counts).force.x + 10.9).abs() < 1e-5);
    }

    #[test]
    fn a_pure_fin_force_is_not_seen_as_cavitator_force() {
        let m = Mount::of(&crate::vehicle::Vehicle::load("tunnel-scale-2015").unwrap());
        let w = m.combine(&SurfaceForces { cav: 0.0, fin: 2.0 }, 0.0);
        let s = m.split(&w);
        assert!(s.cav.abs() < 1e-12 && (s.fin - 2.0).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn counts_saturate_instead_of_wrapping() {
        let m = rotated_mount();
        let w = Wrench { force: Vector3::new(0.0, 0.0, 1e9), torque: Vector3::zeros() };
        assert_eq!(m.to_counts(&w)[2], i32::MIN);
    }
}
