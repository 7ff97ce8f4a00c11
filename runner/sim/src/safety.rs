//! The in-run safety monitor (design decision 6 (ARCHITECTURE.md)): watchdogs on the transducer samples and
//! the flight-computer link, saturation, status words, overload limits on forces and
//! moments, limits on commanded deflections and deflection rates. Checked every loop
//! step without allocation; the first [`Trip`] aborts the run.

use model::mount::{Counts, Wrench};
use model::vehicle::Surfaces;
use std::time::Duration;

/// Why a rig run was aborted. `Copy`, so the loop can hold it without allocating.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trip {
    /// No transducer record for longer than the watchdog.
    TransducerWatchdog { age_ms: f64, limit_ms: f64 },
    /// No valid flight-computer status for longer than the watchdog.
    LinkWatchdog { age_ms: f64, limit_ms: f64, checksum_errors: u64 },
    /// A transducer count at the saturation limit (axis 0–5: Fx Fy Fz Tx Ty Tz).
    Saturated { axis: usize, count: i32 },
    /// The transducer's status word is not healthy.
    TransducerStatus { word: u32 },
    /// The flight computer reports a fault (watchdog, servo, gust, controller, e-stop bits).
    LinkStatus { word: u32 },
    /// |F| or |T| (untared, body axes) above its limit; NaN limit = not watched.
    Overload { force_n: f64, torque_nm: f64, max_force_n: f64, max_torque_nm: f64 },
    /// A commanded deflection beyond the rig's limit (the command was not sent).
    Deflection { surface: &'static str, cmd_deg: f64, limit_deg: f64 },
    /// A commanded deflection rate beyond the rig's limit (the command was not sent).
    Rate { surface: &'static str, rate_deg_s: f64, limit_deg_s: f64 },
    /// A command that is not a finite number.
    NotFinite { surface: &'static str },
    /// A loop step started too late against its absolute deadline, or too many overran in a row.
    Deadline { late_ms: f64, limit_ms: f64, overruns_in_row: u64, limit_in_row: u64 },
    /// Too many transducer records lost within the window.
    LossRate { lost: u64, expected: u64, limit_pct: f64, window_s: f64 },
    /// The measured transport delay would erode the loop's margins below the floors.
    Delay { what: &'static str, delay_ms: f64, limit_ms: f64 },
    /// A value the rig reported that is not finite or beyond its plausible range (degrees:
    /// positions and flow angles), named with its source ("flight computer", "transducer").
    RigValue { source: &'static str, what: &'static str, value_deg: f64, limit_deg: f64 },
    /// The loop's transport delay measured from the physics (docs/rig-protocol.md §3): the
    /// force samples' lag behind the reported deflections plus the link round trip.
    LoopDelay { delay_ms: f64, lag_ms: f64, rtt_ms: f64, allowance_ms: f64, analysed_ms: f64 },
    /// The loop's transport delay grown since the probe, by the transducer's own sample clock
    /// (docs/rig-protocol.md §3): the probe's force lag, the growth of the force records' delay
    /// since then, and the link round trip.
    LoopDelayGrown {
        delay_ms: f64,
        grown_ms: f64,
        probe_lag_ms: f64,
        rtt_ms: f64,
        allowance_ms: f64,
        analysed_ms: f64,
    },
}

/// The flight computer's status bits and their names (docs/rig-protocol.md §2).
pub const FC_STATUS_BITS: [(u32, &str); 5] = [
    (0x01, "WATCHDOG"),
    (0x02, "SERVO_FAULT"),
    (0x04, "GUST_FAULT"),
    (0x08, "CONTROLLER_FAULT"),
    (0x10, "ESTOP"),
];

/// The bits of `word` no version of the protocol defines.
pub const FC_STATUS_UNDEFINED: u32 = !0x1f;

/// "0x00000006 (SERVO_FAULT, GUST_FAULT)": a flight-computer status word with every bit named.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FcStatus(pub u32);

impl std::fmt::Display for FcStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "0x{:08x} (", self.0)?;
        let mut first = true;
        for (bit, name) in FC_STATUS_BITS {
            if self.0 & bit != 0 {
                write!(f, "{}{name}", if first { "" } else { ", " })?;
                first = false;
            }
        }
        if self.0 & FC_STATUS_UNDEFINED != 0 {
            write!(
                f,
                "{}undefined bits 0x{:08x}",
                if first { "" } else { ", " },
                self.0 & FC_STATUS_UNDEFINED
            )?;
            first = false;
        }
        if first {
            write!(f, "healthy")?;
        }
        write!(f, ")")
    }
}

/// "limit X unit", or "no limit" for a limit that is not watched (NaN).
fn limit(f: &mut std::fmt::Formatter<'_>, v: f64, unit: &str) -> std::fmt::Result {
    if v.is_nan() { write!(f, "no limit") } else { write!(f, "limit {v} {unit}") }
}

/// The deadline monitor of a real-time run: how late a step may start, how many may overrun in a row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeadlineLimits {
    pub max_late: Duration,
    pub max_overruns_in_row: u64,
}

impl DeadlineLimits {
    /// The trip for a step that started `late_s` late with `in_row` overruns in a row, if any.
    #[inline]
    pub fn check(&self, late_s: f64, in_row: u64) -> Option<Trip> {
        (late_s > self.max_late.as_secs_f64() || in_row > self.max_overruns_in_row).then_some(
            Trip::Deadline {
                late_ms: late_s * 1e3,
                limit_ms: self.max_late.as_secs_f64() * 1e3,
                overruns_in_row: in_row,
                limit_in_row: self.max_overruns_in_row,
            },
        )
    }
}

impl std::fmt::Display for Trip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::TransducerWatchdog { age_ms, limit_ms } => {
                write!(f, "transducer watchdog: no sample for {age_ms:.1} ms (limit {limit_ms:.0} ms)")
            }
            Self::LinkWatchdog { age_ms, limit_ms, checksum_errors } => write!(
                f,
                "link watchdog: no valid flight-computer status for {age_ms:.1} ms (limit {limit_ms:.0} ms; \
                 {checksum_errors} checksum errors)"
            ),
            Self::Saturated { axis, count } => {
                let name = ["Fx", "Fy", "Fz", "Tx", "Ty", "Tz"].get(axis).copied().unwrap_or("?");
                write!(f, "transducer saturated: {name} = {count} counts")
            }
            Self::TransducerStatus { word } => write!(f, "transducer status 0x{word:08x} (not healthy)"),
            Self::LinkStatus { word } => write!(f, "flight computer status {}", FcStatus(word)),
            Self::Overload { force_n, torque_nm, max_force_n, max_torque_nm } => {
                write!(f, "overload: |F| = {force_n:.1} N (")?;
                limit(f, max_force_n, "N")?;
                write!(f, "), |T| = {torque_nm:.2} N m (")?;
                limit(f, max_torque_nm, "N m")?;
                write!(f, ")")
            }
            Self::Deadline { late_ms, limit_ms, overruns_in_row, limit_in_row } => write!(
                f,
                "loop deadline: a step started {late_ms:.1} ms after its deadline (limit {limit_ms:.0} ms), \
                 {overruns_in_row} overruns in a row (limit {limit_in_row})"
            ),
            Self::LossRate { lost, expected, limit_pct, window_s } => write!(
                f,
                "transducer loss rate: {lost} of {expected} records lost in {window_s:.1} s ({:.1} %, limit {limit_pct} %)",
                100.0 * lost as f64 / expected.max(1) as f64
            ),
            Self::Delay { what, delay_ms, limit_ms } => write!(
                f,
                "transport delay: {what} {delay_ms:.1} ms beyond {limit_ms:.1} ms, the most the gate's margins allow \
                 (the margins would fall below their floors)"
            ),
            Self::Deflection { surface, cmd_deg, limit_deg } => {
                write!(f, "{surface} command {cmd_deg:.2}° beyond the rig limit ±{limit_deg:.2}°")
            }
            Self::Rate { surface, rate_deg_s, limit_deg_s } => write!(
                f,
                "{surface} command rate {rate_deg_s:.0}°/s beyond the rig limit {limit_deg_s:.0}°/s"
            ),
            Self::NotFinite { surface } => write!(f, "{surface} command is not a finite number"),
            Self::RigValue { source, what, value_deg, limit_deg } => {
                if value_deg.is_finite() {
                    write!(
                        f,
                        "{source} reports a {what} of {value_deg:.2}°, beyond the plausible ±{limit_deg:.2}°"
                    )
                } else {
                    write!(f, "{source} reports a {what} that is not a number ({value_deg})")
                }
            }
            Self::LoopDelay { delay_ms, lag_ms, rtt_ms, allowance_ms, analysed_ms } => write!(
                f,
                "loop delay: force path delay {delay_ms:.1} ms (the forces {lag_ms:.1} ms behind the reported \
                 deflections + link round trip {rtt_ms:.2} ms), margins allow {allowance_ms:.1} ms beyond \
                 {analysed_ms:.0} ms"
            ),
            Self::LoopDelayGrown { delay_ms, grown_ms, probe_lag_ms, rtt_ms, allowance_ms, analysed_ms } => {
                write!(
                    f,
                    "loop delay: force path delay {delay_ms:.1} ms (the force records {grown_ms:.1} ms later than at the \
                 probe by the transducer's own sample clock + the probe's force lag {probe_lag_ms:.1} ms + link round \
                 trip {rtt_ms:.2} ms), margins allow {allowance_ms:.1} ms beyond {analysed_ms:.0} ms"
                )
            }
        }
    }
}

/// The limits, resolved (radians, durations).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MonitorLimits {
    pub watchdog: Duration,
    pub link_watchdog: Duration,
    pub saturation_counts: i32,
    pub max_force_n: Option<f64>,
    pub max_torque_nm: Option<f64>,
    /// Largest |deflection| per surface, rad (absolute).
    pub max_deflection: Surfaces,
    /// Largest |deflection rate| between consecutive commands, rad/s.
    pub max_rate: f64,
}

/// What the monitor looks at each step.
#[derive(Clone, Copy, Debug, Default)]
pub struct Inputs {
    /// Time since the newest transducer record arrived.
    pub record_age: Duration,
    /// Time since the newest valid flight-computer status arrived.
    pub link_age: Duration,
    pub counts: Counts,
    pub transducer_status: u32,
    pub link_status: u32,
    /// Untared load, body axes.
    pub wrench: Wrench,
    /// Link checksum errors so far (for the message).
    pub checksum_errors: u64,
}

/// The monitor: limits, the previous command (for rates) and the first trip.
#[derive(Clone, Copy, Debug)]
pub struct Monitor {
    limits: MonitorLimits,
    last_cmd: Option<(f64, Surfaces)>,
    trip: Option<Trip>,
}

impl Monitor {
    /// A monitor with nothing seen yet.
    pub fn new(limits: MonitorLimits) -> Self {
        Self { limits, last_cmd: None, trip: None }
    }

    /// The first trip, if any.
    pub fn tripped(&self) -> Option<Trip> {
        self.trip
    }

    /// The limits it checks.
    pub fn limits(&self) -> &MonitorLimits {
        &self.limits
    }

    /// Raises a trip found outside [`Monitor::check`] (loss rate, delay); the first trip stays.
    pub fn raise(&mut self, t: Trip) -> Option<Trip> {
        self.set(t)
    }

    fn set(&mut self, t: Trip) -> Option<Trip> {
        if self.trip.is_none() {
            self.trip = Some(t);
        }
        self.trip
    }

    /// Checks a command before it is sent: Err = do not send it (the monitor has tripped).
    /// `baseline` is a command known to be allowed (the neutral tare command).
    pub fn command(&mut self, t: f64, cmd: Surfaces) -> Result<(), Trip> {
        if let Some(trip) = self.trip {
            return Err(trip);
        }
        let l = &self.limits;
        for (surface, v, max) in
            [("cavitator", cmd.cav, l.max_deflection.cav), ("fin", cmd.fin, l.max_deflection.fin)]
        {
            if !v.is_finite() {
                return Err(self.set(Trip::NotFinite { surface }).unwrap_or(Trip::NotFinite { surface }));
            }
            if v.abs() > max + 1e-12 {
                let trip = Trip::Deflection { surface, cmd_deg: v.to_degrees(), limit_deg: max.to_degrees() };
                self.set(trip);
                return Err(trip);
            }
        }
        if let Some((t0, prev)) = self.last_cmd {
            let dt = t - t0;
            if dt > 0.0 {
                for (surface, d) in [("cavitator", cmd.cav - prev.cav), ("fin", cmd.fin - prev.fin)] {
                    let rate = d.abs() / dt;
                    if rate > l.max_rate {
                        let trip = Trip::Rate {
                            surface,
                            rate_deg_s: rate.to_degrees(),
                            limit_deg_s: l.max_rate.to_degrees(),
                        };
                        self.set(trip);
                        return Err(trip);
                    }
                }
            }
        }
        self.last_cmd = Some((t, cmd));
        Ok(())
    }

    /// Checks one step's inputs; returns the (first) trip.
    #[inline]
    pub fn check(&mut self, i: &Inputs) -> Option<Trip> {
        if self.trip.is_some() {
            return self.trip;
        }
        let l = self.limits;
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        if i.record_age > l.watchdog {
            return self.set(Trip::TransducerWatchdog { age_ms: ms(i.record_age), limit_ms: ms(l.watchdog) });
        }
        if i.link_age > l.link_watchdog {
            return self.set(Trip::LinkWatchdog {
                age_ms: ms(i.link_age),
                limit_ms: ms(l.link_watchdog),
                checksum_errors: i.checksum_errors,
            });
        }
        if let Some(axis) =
            i.counts.iter().position(|&c| c >= l.saturation_counts || c <= -l.saturation_counts)
        {
            return self.set(Trip::Saturated { axis, count: i.counts[axis] });
        }
        if i.transducer_status != 0 {
            return self.set(Trip::TransducerStatus { word: i.transducer_status });
        }
        if i.link_status != 0 {
            return self.set(Trip::LinkStatus { word: i.link_status });
        }
        let (f, tq) = (i.wrench.force.norm(), i.wrench.torque.norm());
        // A NaN load (a broken reading) is an overload too.
        let over = |v: f64, m: f64| v.is_nan() || v > m;
        if l.max_force_n.is_some_and(|m| over(f, m)) || l.max_torque_nm.is_some_and(|m| over(tq, m)) {
            return self.set(Trip::Overload {
                force_n: f,
                torque_nm: tq,
                max_force_n: l.max_force_n.unwrap_or(f64::NAN),
                max_torque_nm: l.max_torque_nm.unwrap_or(f64::NAN),
            });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn limits() -> MonitorLimits {
        MonitorLimits {
            watchdog: Duration::from_millis(50),
            link_watchdog: Duration::from_millis(50),
            saturation_counts: 1_000_000,
            max_force_n: Some(100.0),
            max_torque_nm: Some(10.0),
            max_deflection: Surfaces { cav: 0.2, fin: 0.1 },
            max_rate: 2.0,
        }
    }

    #[test]
    fn each_limit_trips_with_its_reason_and_the_first_trip_stays() {
        let ok = Inputs {
            record_age: Duration::from_millis(1),
            link_age: Duration::from_millis(1),
            ..Inputs::default()
        };
        let cases: [(Inputs, &str); 6] = [
            (Inputs { record_age: Duration::from_millis(51), ..ok }, "transducer watchdog"),
            (Inputs { link_age: Duration::from_millis(80), checksum_errors: 7, ..ok }, "7 checksum errors"),
            (Inputs { counts: [0, 0, 1_000_000, 0, 0, 0], ..ok }, "Fz = 1000000"),
            (Inputs { transducer_status: 0x400, ..ok }, "transducer status 0x00000400"),
            (Inputs { link_status: 0x10, ..ok }, "flight computer status 0x00000010 (ESTOP)"),
            (
                Inputs {
                    wrench: Wrench { force: Vector3::new(0.0, 0.0, 120.0), torque: Vector3::zeros() },
                    ..ok
                },
                "overload: |F| = 120.0 N",
            ),
        ];
        for (inputs, want) in cases {
            let mut m = Monitor::new(limits());
            assert_eq!(m.check(&ok), None);
            let trip = m.check(&inputs).expect(want);
            assert!(trip.to_string().contains(want), "{trip} vs {want}");
            assert_eq!(m.check(&ok), Some(trip), "the first trip stays");
        }
    }

    #[test]
    fn a_loop_delay_trip_shows_a_loopback_round_trip_to_the_hundredth_of_a_millisecond() {
        // The lowest round trip on one host is tens of microseconds: tenths of a millisecond show 0.0.
        let trip = Trip::LoopDelay {
            delay_ms: 44.04,
            lag_ms: 44.0,
            rtt_ms: 0.04,
            allowance_ms: 38.8,
            analysed_ms: 100.0,
        };
        let text = trip.to_string();
        assert!(text.contains("44.0 ms behind the reported deflections + link round trip 0.04 ms"), "{text}");
    }

    #[test]
    fn every_flight_computer_status_bit_is_named() {
        assert_eq!(FcStatus(0x06).to_string(), "0x00000006 (SERVO_FAULT, GUST_FAULT)");
        assert_eq!(FcStatus(0x01).to_string(), "0x00000001 (WATCHDOG)");
        assert_eq!(FcStatus(0x8000_0010).to_string(), "0x80000010 (ESTOP, undefined bits 0x80000000)");
        assert_eq!(FcStatus(0).to_string(), "0x00000000 (healthy)");
    }

    #[test]
    fn commands_beyond_the_deflection_or_rate_limit_are_refused() {
        let mut m = Monitor::new(limits());
        assert!(m.command(0.0, Surfaces { cav: 0.1, fin: 0.0 }).is_ok());
        // 0.1 rad in 25 ms is 4 rad/s, beyond 2 rad/s.
        let e = m.command(0.025, Surfaces { cav: 0.2, fin: 0.0 }).unwrap_err();
        assert!(e.to_string().contains("cavitator command rate"), "{e}");
        let mut m = Monitor::new(limits());
        let e = m.command(0.0, Surfaces { cav: 0.0, fin: -0.15 }).unwrap_err();
        assert!(e.to_string().contains("fin command -8.59° beyond the rig limit ±5.73°"), "{e}");
        assert!(m.command(1.0, Surfaces::default()).is_err(), "tripped stays tripped");
        let mut m = Monitor::new(limits());
        assert!(m.command(0.0, Surfaces { cav: f64::NAN, fin: 0.0 }).is_err());
    }
}
