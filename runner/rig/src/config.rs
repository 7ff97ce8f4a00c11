//! `RigConfig`: where the rig's transducer and flight-computer link are, how to talk to
//! them, the mount overrides and the limits watched during a run. Loaded from TOML
//! (later a section of the server's configuration) and validated with messages that
//! name the field and the value.

use crate::link::LINK_PORT;
use crate::rdt::RDT_PORT;
use model::error::{Result, config_err};
use model::vehicle::Vehicle;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};
use sim::transducer::Mount;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};

/// How the Net F/T streams.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RdtMode {
    /// One record per datagram (command 0x0002), lowest latency.
    #[default]
    Realtime,
    /// Several records per datagram (command 0x0003), fewer packets.
    Buffered,
}

/// Who runs the pitch controller.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkMode {
    /// The controller runs in the runner, which sends servo commands (the current loop).
    #[default]
    Servo,
    /// The flight computer runs the controller on the state the runner sends it.
    FlightComputer,
}

/// The Net F/T transducer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransducerConfig {
    /// IP address of the Net F/T box (no host names: no DNS on the rig network).
    pub host: String,
    /// Its RDT UDP port (default 49152).
    #[serde(default = "default_rdt_port")]
    pub port: u16,
    /// Its HTTP port, where `netftapi2.xml` gives the active calibration (default 80).
    #[serde(default = "default_http_port")]
    pub http_port: u16,
    /// Read the box's calibration at connect and refuse the run when its counts per force or
    /// torque differ from the mount's (default true; false only for a box without HTTP).
    #[serde(default = "yes")]
    pub check_calibration: bool,
    /// Local address to bind, "ip:port" (default any address, port 49153: a fixed port, so
    /// a second process on the host cannot fly the same rig; tests give "127.0.0.1:0").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bind: Option<String>,
    /// Streaming mode (default realtime).
    #[serde(default)]
    pub mode: RdtMode,
    /// Resend the start command when no record arrived for this long, ms (default 100).
    #[serde(default = "default_retry_ms")]
    pub start_retry_ms: u64,
    /// Give up connecting when no record arrived for this long, ms (default 2000).
    #[serde(default = "default_connect_ms")]
    pub connect_timeout_ms: u64,
    /// Send "set software bias" (0x0042) after the stream starts (default false: the loop tares).
    #[serde(default)]
    pub software_bias: bool,
    /// Counts per newton; default the vehicle's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counts_per_force: Option<f64>,
    /// Counts per newton-metre; default the vehicle's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counts_per_torque: Option<f64>,
    /// Signed rotation sensor → body axes (body = sensor_axes · sensor); default the vehicle's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_axes: Option<[[f64; 3]; 3]>,
    /// Transducer centre → cavitator c.p., forward, m; default the vehicle's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub l_cav: Option<f64>,
    /// Transducer centre → fin c.p., forward, m; default the vehicle's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub l_fin: Option<f64>,
}

/// The flight-computer / servo-controller / gust-generator link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// IP address of the flight computer.
    pub host: String,
    /// Its link UDP port (default 49160).
    #[serde(default = "default_link_port")]
    pub port: u16,
    /// Local address to bind, "ip:port" (default any address, port 49161, fixed like the transducer's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bind: Option<String>,
    /// Who runs the controller (default servo: the runner).
    #[serde(default)]
    pub mode: LinkMode,
    /// Give up connecting when no status arrived for this long, ms (default 2000).
    #[serde(default = "default_connect_ms")]
    pub connect_timeout_ms: u64,
    /// Resend a gust command the status does not confirm after this long, ms (default 100).
    #[serde(default = "default_retry_ms")]
    pub gust_retry_ms: u64,
    /// A HEARTBEAT feeds the flight computer's watchdog at least this often, ms (default 10).
    #[serde(default = "default_heartbeat_ms")]
    pub heartbeat_ms: u64,
}

/// What is watched during a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RigLimits {
    /// The transducer stream is stale after this long without a record, ms (default 20).
    pub stale_ms: u64,
    /// The link is stale after this long without a status, ms (default 200).
    pub link_stale_ms: u64,
    /// A count at or beyond ± this is saturated (default 2147483647, i32::MAX).
    pub saturation_counts: i32,
    /// Overload when the untared force magnitude exceeds this, N (default: the largest force
    /// range of the transducer's active calibration, read at connect; docs/rig-protocol.md §7).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_force_n: Option<f64>,
    /// Overload when the untared torque magnitude exceeds this, N m (default: the calibration's
    /// largest torque range, as for `max_force_n`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_torque_nm: Option<f64>,
    /// Safety watchdog: a run aborts after this long without a transducer record, ms (default 50).
    pub watchdog_ms: u64,
    /// Safety watchdog: a run aborts after this long without a valid link status, ms (default 50).
    pub link_watchdog_ms: u64,
    /// Largest commanded |cavitator deflection|, degrees (default the vehicle's limit).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_cav_deg: Option<f64>,
    /// Largest commanded |fin deflection|, degrees (default the vehicle's limit).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_fin_deg: Option<f64>,
    /// Largest commanded deflection rate between commands, degrees/s (default 1000).
    pub max_rate_deg_s: f64,
    /// Largest |θ − θ0| the rig allows in a run, degrees: the envelope check of a rig run uses
    /// it when it is tighter than the vehicle's (docs/model.md §12; default none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_pitch_deg: Option<f64>,
    /// Largest |q| the rig allows in a run, deg/s, as `max_pitch_deg` (default none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_pitch_rate_deg_s: Option<f64>,
    /// Deadline monitor: a step starting later than this after its deadline trips, ms (default 20).
    pub max_late_ms: f64,
    /// Deadline monitor: more consecutive overruns than this trip (default 50: a loop that
    /// cannot keep up; one stall of `max_late_ms` makes about max_late_ms / h overruns in a row).
    pub max_overruns_in_row: u64,
    /// Largest share of transducer records lost within `loss_window_ms`, % (default 5).
    pub max_loss_pct: f64,
    /// The window of the loss rate, ms (default 1000).
    pub loss_window_ms: u64,
    /// The slowest flight-computer watchdog accepted at connect, ms (default 100).
    pub max_fc_watchdog_ms: u64,
    /// After a run ends: neutral and gust off are resent until the STATUS confirms them, for
    /// at most this long, ms (default 2000).
    pub safe_confirm_ms: u64,
    /// The largest change of the transducer's zero from before the run to after it, N
    /// (default 5): beyond it the run fails, with both readings (docs/rig-protocol.md §7).
    pub max_tare_drift_n: f64,
}

impl RigLimits {
    /// The envelope limits the rig states, for a rig run's envelope checks.
    pub fn envelope(&self) -> plan::RigEnvelope {
        plan::RigEnvelope { pitch_deg: self.max_pitch_deg, pitch_rate_deg_s: self.max_pitch_rate_deg_s }
    }
}

impl Default for RigLimits {
    fn default() -> Self {
        Self {
            stale_ms: 20,
            link_stale_ms: 200,
            saturation_counts: i32::MAX,
            max_force_n: None,
            max_torque_nm: None,
            watchdog_ms: 50,
            link_watchdog_ms: 50,
            max_cav_deg: None,
            max_fin_deg: None,
            max_rate_deg_s: 1000.0,
            max_pitch_deg: None,
            max_pitch_rate_deg_s: None,
            max_late_ms: 20.0,
            max_overruns_in_row: 50,
            max_loss_pct: 5.0,
            loss_window_ms: 1000,
            max_fc_watchdog_ms: 100,
            safe_confirm_ms: 2000,
            max_tare_drift_n: 5.0,
        }
    }
}

/// The whole rig: transducer, link, limits, pacing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    pub transducer: TransducerConfig,
    pub link: LinkConfig,
    #[serde(default)]
    pub limits: RigLimits,
    /// `read(t)` waits for the wall clock to reach t (default true: the rig runs in real time).
    #[serde(default = "yes")]
    pub pace_real_time: bool,
    /// The pre-run gate's floors and thresholds.
    #[serde(default)]
    pub gate: crate::gate::GateConfig,
    /// What the loop's real-time thread asks the OS for.
    #[serde(default)]
    pub realtime: crate::rt::RealtimeConfig,
    /// The rig's name for its host-wide lock (default made of its two addresses).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Folder of the rig lock files (default `hssv-rig-locks` in the system's temp folder).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lock_dir: Option<String>,
    /// The tunnel's data acquisition (`[rig.conditions]`, docs/rig-protocol.md §8): when set,
    /// every rig run reads the measured conditions before it flies and samples them while it
    /// flies (default none: the vehicle file's speed and σ).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<crate::conditions::ConditionsConfig>,
}

/// The local ports a rig run binds by default (fixed: a second binder on the host fails).
pub const LOCAL_RDT_PORT: u16 = 49153;
pub const LOCAL_LINK_PORT: u16 = 49161;

fn default_rdt_port() -> u16 {
    RDT_PORT
}
fn default_http_port() -> u16 {
    crate::netft_http::HTTP_PORT
}
fn default_link_port() -> u16 {
    LINK_PORT
}
fn default_retry_ms() -> u64 {
    100
}
fn default_connect_ms() -> u64 {
    2000
}
fn default_heartbeat_ms() -> u64 {
    10
}
fn yes() -> bool {
    true
}

/// `host:port` as a socket address, or an error naming `field`.
fn endpoint(field: &str, host: &str, port: u16) -> Result<SocketAddr> {
    let ip: IpAddr = host.trim().parse().map_err(|_| {
        config_err(format!("rig: {field}.host must be an IP address like 192.168.1.1, got '{host}'"))
    })?;
    if port == 0 {
        return Err(config_err(format!("rig: {field}.port must be 1 to 65535, got 0")));
    }
    if ip.is_unspecified() || ip.is_multicast() {
        return Err(config_err(format!("rig: {field}.host must be a device's address, got '{host}'")));
    }
    Ok(SocketAddr::new(ip, port))
}

/// An optional local `ip:port` to bind (default any address, `port`), or an error naming `field`.
fn bind_addr(field: &str, bind: &Option<String>, peer: &SocketAddr, port: u16) -> Result<SocketAddr> {
    match bind {
        None => {
            let any: IpAddr =
                if peer.is_ipv4() { Ipv4Addr::UNSPECIFIED.into() } else { Ipv6Addr::UNSPECIFIED.into() };
            Ok(SocketAddr::new(any, port))
        }
        Some(b) => b.trim().parse().map_err(|_| {
            config_err(format!("rig: {field}.bind must be a local address like 0.0.0.0:0, got '{b}'"))
        }),
    }
}

impl RigConfig {
    /// A configuration for a rig (or emulator) at `host` with the given ports and defaults
    /// elsewhere, except the local ports: any free one on `host` (tests and benchmarks on one
    /// machine run several at once; the host-wide lock still keeps one process per rig).
    pub fn at(host: &str, rdt_port: u16, link_port: u16) -> Self {
        Self {
            transducer: TransducerConfig {
                host: host.into(),
                port: rdt_port,
                http_port: default_http_port(),
                check_calibration: true,
                bind: Some(format!("{host}:0")),
                mode: RdtMode::default(),
                start_retry_ms: default_retry_ms(),
                connect_timeout_ms: default_connect_ms(),
                software_bias: false,
                counts_per_force: None,
                counts_per_torque: None,
                sensor_axes: None,
                l_cav: None,
                l_fin: None,
            },
            link: LinkConfig {
                host: host.into(),
                port: link_port,
                bind: Some(format!("{host}:0")),
                mode: LinkMode::default(),
                connect_timeout_ms: default_connect_ms(),
                gust_retry_ms: default_retry_ms(),
                heartbeat_ms: default_heartbeat_ms(),
            },
            limits: RigLimits::default(),
            pace_real_time: true,
            gate: crate::gate::GateConfig::default(),
            realtime: crate::rt::RealtimeConfig::default(),
            name: None,
            lock_dir: None,
            conditions: None,
        }
    }

    /// The rig's name for its lock: `name`, or its transducer and link addresses.
    pub fn lock_name(&self) -> Result<String> {
        Ok(match &self.name {
            Some(n) => n.clone(),
            None => format!("{}-{}", self.transducer_addr()?, self.link_addr()?),
        })
    }

    /// Every host-wide lock a rig run takes (docs/rig-protocol.md §7): the rig's name, and
    /// each of its addresses (transducer and flight-computer link, `udp-IP:PORT` with the IP
    /// in canonical form), so a second process with another name but the same rig is refused too.
    pub fn lock_names(&self) -> Result<Vec<String>> {
        let canonical = |a: std::net::SocketAddr| {
            format!("udp-{}", std::net::SocketAddr::new(a.ip().to_canonical(), a.port()))
        };
        let mut names =
            vec![self.lock_name()?, canonical(self.transducer_addr()?), canonical(self.link_addr()?)];
        names.dedup();
        Ok(names)
    }

    /// The folder of the rig lock files.
    pub fn lock_dir(&self) -> std::path::PathBuf {
        self.lock_dir.as_ref().map_or_else(|| std::env::temp_dir().join("hssv-rig-locks"), Into::into)
    }

    /// The deadline monitor's limits for the loop.
    pub fn deadline_limits(&self) -> sim::safety::DeadlineLimits {
        sim::safety::DeadlineLimits {
            max_late: std::time::Duration::from_secs_f64(self.limits.max_late_ms * 1e-3),
            max_overruns_in_row: self.limits.max_overruns_in_row,
        }
    }

    /// Parses TOML text; `origin` names it in errors. Validates.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let c: Self =
            toml::from_str(text).map_err(|e| config_err(format!("rig {origin}: {}", e.message())))?;
        c.validate().map_err(|e| config_err(format!("{origin}: {e}")))?;
        Ok(c)
    }

    /// Reads and parses a TOML file.
    pub fn load(path: &str) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| model::Error::Io { path: path.to_string(), source })?;
        Self::from_toml(&text, path)
    }

    /// The transducer's address.
    pub fn transducer_addr(&self) -> Result<SocketAddr> {
        endpoint("transducer", &self.transducer.host, self.transducer.port)
    }

    /// The Net F/T's HTTP address (its configuration page).
    pub fn transducer_http_addr(&self) -> Result<SocketAddr> {
        endpoint("transducer", &self.transducer.host, self.transducer.http_port)
    }

    /// The flight computer's address.
    pub fn link_addr(&self) -> Result<SocketAddr> {
        endpoint("link", &self.link.host, self.link.port)
    }

    /// The local addresses to bind for the transducer and the link.
    pub fn bind_addrs(&self) -> Result<(SocketAddr, SocketAddr)> {
        Ok((
            bind_addr("transducer", &self.transducer.bind, &self.transducer_addr()?, LOCAL_RDT_PORT)?,
            bind_addr("link", &self.link.bind, &self.link_addr()?, LOCAL_LINK_PORT)?,
        ))
    }

    /// Checks every value, with a message naming the field, the rule and the value.
    pub fn validate(&self) -> Result<()> {
        self.bind_addrs()?;
        if let Some(c) = &self.conditions {
            c.validate().map_err(|e| config_err(format!("rig: {e}")))?;
        }
        let t = &self.transducer;
        for (name, v, lo, hi) in [
            ("transducer.start_retry_ms", t.start_retry_ms, 1, 10_000),
            ("transducer.connect_timeout_ms", t.connect_timeout_ms, 1, 60_000),
            ("link.connect_timeout_ms", self.link.connect_timeout_ms, 1, 60_000),
            ("link.gust_retry_ms", self.link.gust_retry_ms, 1, 10_000),
            ("limits.stale_ms", self.limits.stale_ms, 1, 10_000),
            ("limits.link_stale_ms", self.limits.link_stale_ms, 1, 10_000),
            ("limits.watchdog_ms", self.limits.watchdog_ms, 1, 10_000),
            ("limits.link_watchdog_ms", self.limits.link_watchdog_ms, 1, 10_000),
            ("limits.loss_window_ms", self.limits.loss_window_ms, 10, 60_000),
            ("limits.max_fc_watchdog_ms", self.limits.max_fc_watchdog_ms, 1, 10_000),
            ("limits.safe_confirm_ms", self.limits.safe_confirm_ms, 1, 60_000),
            ("link.heartbeat_ms", self.link.heartbeat_ms, 1, 1_000),
        ] {
            if !(lo..=hi).contains(&v) {
                return Err(config_err(format!("rig: {name} must be {lo} to {hi} ms, got {v}")));
            }
        }
        if !(self.limits.max_loss_pct.is_finite() && (0.0..=100.0).contains(&self.limits.max_loss_pct)) {
            return Err(config_err(format!(
                "rig: limits.max_loss_pct must be 0 to 100 %, got {}",
                self.limits.max_loss_pct
            )));
        }
        if self.limits.max_overruns_in_row == 0 {
            return Err(config_err("rig: limits.max_overruns_in_row must be >= 1, got 0"));
        }
        if self.link.heartbeat_ms * 2 > self.limits.max_fc_watchdog_ms {
            return Err(config_err(format!(
                "rig: link.heartbeat_ms ({}) must be at most half of limits.max_fc_watchdog_ms ({}), \
                 or the flight computer's watchdog could fire between two heartbeats",
                self.link.heartbeat_ms, self.limits.max_fc_watchdog_ms
            )));
        }
        if t.check_calibration && t.http_port == 0 {
            return Err(config_err("rig: transducer.http_port must be 1 to 65535, got 0"));
        }
        if self.limits.saturation_counts <= 0 {
            return Err(config_err(format!(
                "rig: limits.saturation_counts must be > 0, got {}",
                self.limits.saturation_counts
            )));
        }
        let positive = [
            ("transducer.counts_per_force", t.counts_per_force),
            ("transducer.counts_per_torque", t.counts_per_torque),
            ("limits.max_force_n", self.limits.max_force_n),
            ("limits.max_torque_nm", self.limits.max_torque_nm),
            ("limits.max_cav_deg", self.limits.max_cav_deg),
            ("limits.max_fin_deg", self.limits.max_fin_deg),
            ("limits.max_rate_deg_s", Some(self.limits.max_rate_deg_s)),
            ("limits.max_pitch_deg", self.limits.max_pitch_deg),
            ("limits.max_pitch_rate_deg_s", self.limits.max_pitch_rate_deg_s),
            ("limits.max_late_ms", Some(self.limits.max_late_ms)),
            ("limits.max_tare_drift_n", Some(self.limits.max_tare_drift_n)),
        ];
        for (name, v) in positive {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return Err(config_err(format!("rig: {name} must be a finite number > 0, got {v}")));
            }
        }
        for (name, v) in [("transducer.l_cav", t.l_cav), ("transducer.l_fin", t.l_fin)] {
            if let Some(v) = v
                && !v.is_finite()
            {
                return Err(config_err(format!("rig: {name} must be a finite number, got {v}")));
            }
        }
        self.gate.validate()?;
        self.realtime.validate()?;
        if let Some(a) = t.sensor_axes {
            let r = Matrix3::from_fn(|i, j| a[i][j]);
            if r.iter().any(|v| !v.is_finite()) || (r * r.transpose() - Matrix3::identity()).amax() > 1e-9 {
                return Err(config_err(format!(
                    "rig: transducer.sensor_axes must be an orthonormal (signed rotation) matrix, got {a:?}"
                )));
            }
        }
        Ok(())
    }

    /// The safety monitor's limits for `vehicle` (deflection limits default to the vehicle's).
    pub fn monitor_limits(&self, vehicle: &Vehicle) -> sim::safety::MonitorLimits {
        let l = &self.limits;
        let ms = std::time::Duration::from_millis;
        sim::safety::MonitorLimits {
            watchdog: ms(l.watchdog_ms),
            link_watchdog: ms(l.link_watchdog_ms),
            saturation_counts: l.saturation_counts,
            max_force_n: l.max_force_n,
            max_torque_nm: l.max_torque_nm,
            max_deflection: model::vehicle::Surfaces {
                cav: l.max_cav_deg.map_or(vehicle.cav_limit, f64::to_radians),
                fin: l.max_fin_deg.map_or(vehicle.fin_limit, f64::to_radians),
            },
            max_rate: l.max_rate_deg_s.to_radians(),
        }
    }

    /// The vehicle's mount with this rig's overrides (counts per unit, axes, distances).
    pub fn mount(&self, vehicle: &Vehicle) -> Result<Mount> {
        self.validate()?;
        let t = &self.transducer;
        let mut m = Mount::of(vehicle);
        if let Some(v) = t.counts_per_force {
            m.counts_per_force = v;
        }
        if let Some(v) = t.counts_per_torque {
            m.counts_per_torque = v;
        }
        if let Some(a) = t.sensor_axes {
            m.sensor_to_body = Matrix3::from_fn(|i, j| a[i][j]);
        }
        m.l_cav = t.l_cav.unwrap_or(m.l_cav);
        m.l_fin = t.l_fin.unwrap_or(m.l_fin);
        if (m.l_cav - m.l_fin).abs() < 1e-6 {
            return Err(config_err(format!(
                "rig: l_cav ({}) and l_fin ({}) must differ, or the forces cannot be separated",
                m.l_cav, m.l_fin
            )));
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two configurations of one rig under different names share every address lock, with
    /// the addresses in canonical form (an IPv4-mapped IPv6 address is the IPv4 one).
    #[test]
    fn the_rig_locks_name_each_address_in_canonical_form() {
        let mut a = RigConfig::at("127.0.0.1", 49152, 49160);
        a.name = Some("tunnel-A".into());
        let mut b = RigConfig::at("::ffff:127.0.0.1", 49152, 49160);
        b.name = Some("tunnel-B".into());
        let (la, lb) = (a.lock_names().unwrap(), b.lock_names().unwrap());
        assert_eq!(la, ["tunnel-A", "udp-127.0.0.1:49152", "udp-127.0.0.1:49160"]);
        assert_eq!(la[1..], lb[1..]);
    }

    const GOOD: &str = r#"
pace_real_time = true
[transducer]
host = "192.168.1.1"
mode = "buffered"
counts_per_force = 1000000.0
[link]
host = "192.168.1.2"
port = 5000
mode = "flight_computer"
[limits]
stale_ms = 15
max_force_n = 600.0
"#;

    #[test]
    fn parses_with_defaults() {
        let c = RigConfig::from_toml(GOOD, "rig.toml").unwrap();
        assert_eq!(c.transducer_addr().unwrap().to_string(), "192.168.1.1:49152");
        assert_eq!(c.link_addr().unwrap().to_string(), "192.168.1.2:5000");
        assert_eq!(c.transducer.mode, RdtMode::Buffered);
        assert_eq!(c.link.mode, LinkMode::FlightComputer);
        assert_eq!(c.transducer.start_retry_ms, 100);
        assert_eq!(c.limits.link_stale_ms, 200);
        // Fixed local ports by default: a second process on the host cannot bind them.
        let (rdt, link) = c.bind_addrs().unwrap();
        assert_eq!((rdt.port(), link.port()), (LOCAL_RDT_PORT, LOCAL_LINK_PORT));
        assert_eq!(c.lock_name().unwrap(), "192.168.1.1:49152-192.168.1.2:5000");
        let v = Vehicle::load("tunnel-scale-2015").unwrap();
        let m = c.mount(&v).unwrap();
        assert_eq!(m.counts_per_force, 1e6);
        assert_eq!(m.counts_per_torque, v.config.counts_per_torque);
        assert_eq!(m.l_cav, v.config.l_cav);
        let back = RigConfig::from_toml(&toml::to_string(&c).unwrap(), "again").unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn bad_values_say_what_is_wrong() {
        let cases = [
            (GOOD.replace("\"192.168.1.1\"", "\"tunnel-box\""), "transducer.host must be an IP address"),
            (GOOD.replace("port = 5000", "port = 0"), "link.port must be 1 to 65535, got 0"),
            (GOOD.replace("port = 5000", "port = 70000"), "rig rig.toml:"),
            (GOOD.replace("stale_ms = 15", "stale_ms = 0"), "limits.stale_ms must be 1 to 10000 ms, got 0"),
            (
                GOOD.replace("max_force_n = 600.0", "max_force_n = -1.0"),
                "limits.max_force_n must be a finite number > 0",
            ),
            (GOOD.replace("mode = \"buffered\"", "mode = \"fast\""), "unknown variant `fast`"),
            (GOOD.replace("[limits]", "[limits]\nstale = 3"), "unknown field `stale`"),
            (GOOD.replace("\"192.168.1.1\"", "\"0.0.0.0\""), "must be a device's address"),
            (
                GOOD.replace(
                    "counts_per_force = 1000000.0",
                    "sensor_axes = [[1.0,0.0,0.0],[0.0,1.0,0.0],[0.0,0.0,2.0]]",
                ),
                "sensor_axes must be an orthonormal",
            ),
            (GOOD.replace("[link]", "bind = \"nowhere\"\n[link]"), "transducer.bind must be a local address"),
            (
                GOOD.replace("stale_ms = 15", "max_loss_pct = 120.0"),
                "limits.max_loss_pct must be 0 to 100 %, got 120",
            ),
            (
                GOOD.replace("stale_ms = 15", "max_late_ms = 0.0"),
                "limits.max_late_ms must be a finite number > 0",
            ),
            (
                GOOD.replace("port = 5000", "port = 5000\nheartbeat_ms = 80"),
                "link.heartbeat_ms (80) must be at most half of limits.max_fc_watchdog_ms (100)",
            ),
            (
                GOOD.replace("stale_ms = 15", "max_overruns_in_row = 0"),
                "limits.max_overruns_in_row must be >= 1",
            ),
        ];
        for (text, want) in cases {
            let e = RigConfig::from_toml(&text, "rig.toml").unwrap_err().to_string();
            assert!(e.contains(want), "{want}: {e}");
        }
        let mut c = RigConfig::at("127.0.0.1", 1, 2);
        c.transducer.l_cav = Some(0.1);
        c.transducer.l_fin = Some(0.1);
        let e = c.mount(&Vehicle::load("tunnel-scale-2015").unwrap()).unwrap_err().to_string();
        assert!(e.contains("must differ"), "{e}");
    }
}
