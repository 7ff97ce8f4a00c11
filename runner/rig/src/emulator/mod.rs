//! The rig emulator: one process that plays the water tunnel. It answers the ATI RDT
//! protocol with counts produced by the `SimTransducer` physics, stepped in real time at
//! its rate (up to 7 kHz and beyond), and plays the flight computer, the servos and the
//! gust generator on the link: servo commands drive the simulated servos, the status
//! reports their measured positions. Faults are injected on request ([`Faults`]).
//!
//! It also serves the box's HTTP configuration page (`http.rs`, `rig::netft_http`) with the
//! calibration its counts are produced with, and answers every RDT command of ATI's table:
//! stop, real-time, buffered and multi-unit streaming, reset threshold latch, software bias.
//!
//! Pacing: absolute deadlines start + k·h; the thread sleeps until the next one, and when
//! it wakes late it steps every missed sample at once (buffered mode packs them).

mod faults;
mod http;

pub use faults::{Faults, OutboxStats};

use crate::link::{self, MAX_PACKET, Message, Packet, Status, fc_status};
use crate::netft_http::{ConfigPage, HTTP_PORT};
use crate::rdt::{RECORD_LEN, RdtCommand, RdtRecord, RdtRequest};
use faults::{Channel, Outbox};
use model::controller::{Cascade, Controller, limit};
use model::error::{Result, config_err};
use model::noise::Rng;
use model::trim::{Trim, TrimMode, trim};
use model::vehicle::{Surfaces, Vehicle};
use serde::{Deserialize, Serialize};
use sim::transducer::sim::{SimConfig, SimTransducer};
use sim::transducer::{Counts, Gust, Reading, TransducerBackend};
use std::io::ErrorKind;
use std::net::{IpAddr, SocketAddr, TcpListener, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The emulator's settings; every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EmulatorConfig {
    /// Vehicle preset name or TOML file (default tunnel-scale-2015).
    pub vehicle: String,
    /// The simulated transducer (its `step_s` is replaced by 1 / `rate_hz`).
    pub sim: SimConfig,
    /// Sample rate of the transducer and the physics, Hz (default 1000; the Net F/T goes to about 7000).
    pub rate_hz: f64,
    /// Address to listen on (default 127.0.0.1).
    pub host: String,
    /// RDT port (default 49152; 0 picks a free one).
    pub rdt_port: u16,
    /// Link port (default 49160; 0 picks a free one).
    pub link_port: u16,
    /// HTTP port of the configuration page (default 80, or a free one when 80 cannot be
    /// bound or `rdt_port` is 0; 0 picks a free one).
    pub http_port: Option<u16>,
    /// Serial number of the active calibration (`cfgcalsn`, default FT-EMU-0001).
    pub calibration_serial: String,
    /// Index of the active calibration (`cfgcalsel`, 0–15, default 0).
    pub calibration_index: u8,
    /// Counts per newton of the box's calibration (default the vehicle's `counts_per_force`):
    /// the counts are produced with it and the page reports it.
    pub counts_per_force: Option<f64>,
    /// Counts per newton-metre of the box's calibration (default the vehicle's `counts_per_torque`).
    pub counts_per_torque: Option<f64>,
    /// A monitor condition (threshold) that latches until RDT command 0x0041 (default none).
    pub monitor: Option<MonitorCondition>,
    /// Records per datagram in buffered mode (default 10).
    pub records_per_packet: usize,
    /// Status packets per second on the link (default 1000; at most the rate).
    pub status_rate_hz: f64,
    /// No runner packet for this long → surfaces to neutral, gust off, WATCHDOG bit latched
    /// until a RESET, ms (default 100; reported in STATUS).
    pub watchdog_ms: u64,
    /// Seed of the physics noise and of the faults (default 1).
    pub seed: u64,
    /// Flight-computer mode: run this controller (preset or file) on the state the runner sends.
    pub fc_controller: Option<String>,
    /// Stop by itself after this long, s (default: run until stopped).
    pub exit_after_s: Option<f64>,
    /// Tunnel speed reported in STATUS, m/s (default the vehicle's speed).
    pub tunnel_speed_m_s: Option<f64>,
    /// Print every change of servo command, gust command and the watchdog on stdout
    /// (`servo …`, `gust …`, `watchdog …` lines): what the rig was told, for tests and benchmarks.
    pub log_commands: bool,
    /// Run the emulator thread with SCHED_FIFO where the system allows (default false).
    pub realtime: bool,
    pub faults: Faults,
    /// Port of the tunnel's conditions over Modbus/TCP (`crate::conditions`; 0 picks a free
    /// one; default: not served).
    pub conditions_port: Option<u16>,
    /// The emulated tunnel's conditions: start, lag, drift, faults.
    pub conditions: crate::conditions::TunnelConfig,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            vehicle: plan::DEFAULT_VEHICLE.into(),
            sim: SimConfig::default(),
            rate_hz: 1000.0,
            host: "127.0.0.1".into(),
            rdt_port: crate::rdt::RDT_PORT,
            link_port: link::LINK_PORT,
            http_port: None,
            calibration_serial: "FT-EMU-0001".into(),
            calibration_index: 0,
            counts_per_force: None,
            counts_per_torque: None,
            monitor: None,
            records_per_packet: 10,
            status_rate_hz: 1000.0,
            watchdog_ms: 100,
            seed: 1,
            fc_controller: None,
            exit_after_s: None,
            tunnel_speed_m_s: None,
            log_commands: false,
            realtime: false,
            faults: Faults::default(),
            conditions_port: None,
            conditions: crate::conditions::TunnelConfig::default(),
        }
    }
}

impl EmulatorConfig {
    /// Parses TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| config_err(format!("emulator {origin}: {}", e.message())))
    }

    /// Reads a TOML file.
    pub fn load(path: &str) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| model::Error::Io { path: path.to_string(), source })?;
        Self::from_toml(&text, path)
    }

    /// Checks every value, naming the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.rate_hz.is_finite() && self.rate_hz >= 10.0 && self.rate_hz <= 20_000.0) {
            return Err(config_err(format!(
                "emulator: rate_hz must be 10 to 20000 Hz, got {}",
                self.rate_hz
            )));
        }
        if !(self.status_rate_hz.is_finite() && self.status_rate_hz > 0.0) {
            return Err(config_err(format!(
                "emulator: status_rate_hz must be > 0, got {}",
                self.status_rate_hz
            )));
        }
        if !(1..=crate::rdt::MAX_RECORDS_PER_DATAGRAM).contains(&self.records_per_packet) {
            return Err(config_err(format!(
                "emulator: records_per_packet must be 1 to {}, got {}",
                crate::rdt::MAX_RECORDS_PER_DATAGRAM,
                self.records_per_packet
            )));
        }
        if !(1..=60_000).contains(&self.watchdog_ms) {
            return Err(config_err(format!(
                "emulator: watchdog_ms must be 1 to 60000 ms, got {}",
                self.watchdog_ms
            )));
        }
        if let Some(v) = self.exit_after_s
            && !(v.is_finite() && v > 0.0)
        {
            return Err(config_err(format!("emulator: exit_after_s must be > 0 s, got {v}")));
        }
        if let Some(v) = self.tunnel_speed_m_s
            && !(v.is_finite() && v > 0.0)
        {
            return Err(config_err(format!("emulator: tunnel_speed_m_s must be > 0 m/s, got {v}")));
        }
        if self.calibration_index > 15 {
            return Err(config_err(format!(
                "emulator: calibration_index must be 0 to 15, got {}",
                self.calibration_index
            )));
        }
        for (name, v) in
            [("counts_per_force", self.counts_per_force), ("counts_per_torque", self.counts_per_torque)]
        {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return Err(config_err(format!("emulator: {name} must be a finite number > 0, got {v}")));
            }
        }
        if let Some(m) = &self.monitor {
            m.axis_index()?;
        }
        self.host
            .parse::<IpAddr>()
            .map_err(|_| config_err(format!("emulator: host must be an IP address, got '{}'", self.host)))?;
        self.conditions.validate().map_err(|e| config_err(format!("emulator: {e}")))?;
        self.faults.validate()
    }
}

/// A Net F/T monitor condition: when |counts| on `axis` exceeds `above_counts` the box
/// latches it (status bit [`MONITOR_LATCH_STATUS`] in every record, `runmcl` 1 and `runmco`
/// the output code on the page) until RDT command 0x0041 resets the latch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorCondition {
    /// `fx`, `fy`, `fz`, `tx`, `ty` or `tz` (sensor axes, after the software bias).
    pub axis: String,
    /// The threshold, counts.
    pub above_counts: i64,
    /// The output code reported while latched (default 1).
    #[serde(default = "one")]
    pub output_code: u8,
}

fn one() -> u8 {
    1
}

/// Runner packets held for the command-direction delay at most (10 s of 1 kHz traffic, and more).
const MAX_INBOX: usize = 1 << 16;

/// The status-word bit of a latched monitor condition.
pub const MONITOR_LATCH_STATUS: u32 = 0x0000_0001;

impl MonitorCondition {
    fn axis_index(&self) -> Result<usize> {
        ["fx", "fy", "fz", "tx", "ty", "tz"].iter().position(|a| *a == self.axis).ok_or_else(|| {
            config_err(format!(
                "emulator: monitor.axis must be fx, fy, fz, tx, ty or tz, got '{}'",
                self.axis
            ))
        })
    }
}

/// What the emulator did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EmulatorStats {
    /// Physics steps (= samples) taken.
    pub steps: u64,
    /// Records put in datagrams.
    pub records: u64,
    pub outbox: OutboxStats,
    /// Requests and link packets that were not valid.
    pub bad_requests: u64,
    /// Times the monitor condition latched.
    pub latches: u64,
    pub link_checksum_errors: u64,
    /// Wake-ups that found more than one sample due.
    pub late_wakeups: u64,
    /// The most samples due at one wake-up.
    pub max_batch: u64,
    /// Seconds it ran.
    pub elapsed_s: f64,
}

impl EmulatorStats {
    /// Samples per second achieved.
    pub fn rate_hz(&self) -> f64 {
        if self.elapsed_s > 0.0 { self.steps as f64 / self.elapsed_s } else { 0.0 }
    }
}

/// An RDT stream in progress.
#[derive(Clone, Copy, Debug)]
struct Stream {
    client: SocketAddr,
    buffered: bool,
    /// Records still to send; `None` = until stopped.
    remaining: Option<u32>,
    rdt_sequence: u32,
}

/// The flight computer's own controller (flight-computer mode).
struct FlightComputer {
    cascade: Cascade,
    every: u64,
    state: Option<(link::StateMsg, Instant)>,
}

/// The emulator: sockets bound, physics ready; `run` plays until stopped.
pub struct Emulator {
    cfg: EmulatorConfig,
    rdt: UdpSocket,
    link: UdpSocket,
    /// The configuration page's listener, until `run` hands it to the HTTP thread.
    http: Option<TcpListener>,
    http_addr: SocketAddr,
    page: ConfigPage,
    live: Arc<http::LiveState>,
    /// The monitor condition's axis and threshold, and whether it has latched.
    monitor: Option<(usize, i64)>,
    latched: bool,
    vehicle: Vehicle,
    trim: Trim,
    sim: SimTransducer,
    h: f64,
    k: u64,
    last: Reading,
    stream: Option<Stream>,
    stream_epoch: Option<Instant>,
    batch: Vec<u8>,
    bias: Counts,
    ft_sequence: u32,
    link_peer: Option<SocketAddr>,
    /// Runner packets received and not yet in effect (the command-direction delay).
    inbox: std::collections::VecDeque<(Instant, Vec<u8>, SocketAddr)>,
    last_link_rx: Option<Instant>,
    ack: (u32, u64),
    link_sequence: u32,
    watchdog: bool,
    cmd: Surfaces,
    logged_servo: bool,
    logged_gust: bool,
    /// The stall and link-loss faults' starts were logged (`stall wall_us=…`, `link loss
    /// wall_us=…`, once each).
    logged_stall: bool,
    logged_link_loss: bool,
    gust: Gust,
    fc: Option<FlightComputer>,
    status_every: u64,
    outbox: Outbox,
    stats: EmulatorStats,
    /// Counts per newton of the transducer (for the overload and bias-step faults).
    counts_per_force: f64,
}

fn io(what: &str, e: std::io::Error) -> model::Error {
    model::Error::Io { path: format!("emulator {what}"), source: e }
}

impl Emulator {
    /// Validates `cfg`, builds the physics and binds both ports.
    pub fn bind(cfg: &EmulatorConfig) -> Result<Self> {
        cfg.validate()?;
        let mut vehicle = Vehicle::load(&cfg.vehicle)?;
        // The box's calibration scales the counts the physics produces.
        if let Some(v) = cfg.counts_per_force {
            vehicle.config.counts_per_force = v;
        }
        if let Some(v) = cfg.counts_per_torque {
            vehicle.config.counts_per_torque = v;
        }
        let trim = trim(&vehicle, TrimMode::Supported)?;
        let h = 1.0 / cfg.rate_hz;
        let sim_cfg = SimConfig { step_s: h, ..cfg.sim.clone() };
        let mut rng = Rng::new(cfg.seed);
        let sim = SimTransducer::new(&vehicle, &trim, &sim_cfg, cfg.seed)?;
        let fc = match &cfg.fc_controller {
            None => None,
            Some(name) => {
                let c = Controller::load(name)?;
                let every = sim::engine::whole_steps(
                    c.sample_time_s,
                    h,
                    "the flight computer's controller sample time",
                )?;
                Some(FlightComputer { cascade: c.cascade(), every: every as u64, state: None })
            }
        };
        let ip: IpAddr = cfg.host.parse().map_err(|_| config_err("emulator: bad host"))?;
        let rdt = UdpSocket::bind(SocketAddr::new(ip, cfg.rdt_port)).map_err(|e| io("RDT port", e))?;
        let link = UdpSocket::bind(SocketAddr::new(ip, cfg.link_port)).map_err(|e| io("link port", e))?;
        for s in [&rdt, &link] {
            s.set_nonblocking(true).map_err(|e| io("socket", e))?;
        }
        let http = bind_http(ip, cfg)?;
        let http_addr = http.local_addr().map_err(|e| io("HTTP port", e))?;
        let page = ConfigPage {
            product: "Net F/T".into(),
            config_name: "hssv rig-emulator".into(),
            config_index: 0,
            calibration_index: cfg.calibration_index,
            calibration_serial: cfg.calibration_serial.clone(),
            counts_per_force: vehicle.config.counts_per_force,
            counts_per_torque: vehicle.config.counts_per_torque,
            force_unit: "N".into(),
            torque_unit: "Nm".into(),
            rdt_rate_hz: cfg.rate_hz,
            rdt_buffer_records: cfg.records_per_packet,
            status: 0,
            latched: false,
            latch_output: cfg.monitor.as_ref().map_or(0, |m| m.output_code),
            bias: [0; 6],
        };
        let monitor = match &cfg.monitor {
            Some(m) => Some((m.axis_index()?, m.above_counts)),
            None => None,
        };
        let status_every = ((cfg.rate_hz / cfg.status_rate_hz).round() as u64).max(1);
        let outbox = Outbox::new(cfg.faults.clone(), rng.split());
        let counts_per_force = sim::transducer::Mount::of(&vehicle).counts_per_force;
        Ok(Self {
            cfg: cfg.clone(),
            rdt,
            link,
            http: Some(http),
            http_addr,
            page,
            live: Arc::new(http::LiveState::default()),
            monitor,
            latched: false,
            cmd: trim.surfaces,
            vehicle,
            trim,
            sim,
            h,
            k: 0,
            last: Reading::default(),
            stream: None,
            stream_epoch: None,
            batch: Vec::with_capacity(RECORD_LEN * cfg.records_per_packet),
            bias: [0; 6],
            ft_sequence: 0,
            link_peer: None,
            inbox: std::collections::VecDeque::new(),
            last_link_rx: None,
            ack: (0, 0),
            link_sequence: 0,
            watchdog: false,
            logged_servo: false,
            logged_gust: false,
            logged_stall: false,
            logged_link_loss: false,
            gust: Gust::default(),
            fc,
            status_every,
            outbox,
            stats: EmulatorStats::default(),
            counts_per_force,
        })
    }

    /// The bound RDT address.
    pub fn rdt_addr(&self) -> SocketAddr {
        self.rdt.local_addr().unwrap_or_else(|_| SocketAddr::from(([127, 0, 0, 1], 0)))
    }

    /// The bound link address.
    pub fn link_addr(&self) -> SocketAddr {
        self.link.local_addr().unwrap_or_else(|_| SocketAddr::from(([127, 0, 0, 1], 0)))
    }

    /// The bound address of the HTTP configuration page.
    pub fn http_addr(&self) -> SocketAddr {
        self.http_addr
    }

    /// Runs on another thread until the handle is stopped or dropped.
    pub fn spawn(self) -> Result<EmulatorHandle> {
        let (rdt, link, http) = (self.rdt_addr(), self.link_addr(), self.http_addr());
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let mut me = self;
        let thread = std::thread::Builder::new()
            .name("rig-emulator".into())
            .spawn(move || me.run(&s))
            .map_err(|e| io("thread", e))?;
        Ok(EmulatorHandle { stop, thread: Some(thread), rdt, link, http })
    }

    /// Seconds of streaming since the first start command (None before it).
    fn streamed_s(&self, now: Instant) -> Option<f64> {
        self.stream_epoch.map(|e| (now - e).as_secs_f64())
    }

    fn after(&self, when: Option<f64>, now: Instant) -> bool {
        matches!((when, self.streamed_s(now)), (Some(w), Some(s)) if s >= w)
    }

    /// Inside the configured RDT loss burst.
    fn in_loss_burst(&self, now: Instant) -> bool {
        let f = &self.cfg.faults;
        match (f.loss_burst_after_s, self.streamed_s(now)) {
            (Some(at), Some(s)) => s >= at && s < at + f.loss_burst_ms.unwrap_or(200.0) * 1e-3,
            _ => false,
        }
    }

    /// The command is the neutral one (the trim deflections).
    fn is_neutral(&self, c: Surfaces) -> bool {
        let n = self.trim.surfaces;
        (c.cav - n.cav).abs() < 1e-9 && (c.fin - n.fin).abs() < 1e-9
    }

    /// One `log_commands` line on stdout, with the wall clock (µs since the Unix epoch).
    fn log(&self, what: std::fmt::Arguments<'_>) {
        if self.cfg.log_commands {
            let us = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_micros());
            println!("{what} wall_us={us}");
        }
    }

    /// Plays the tunnel until `stop` is raised (or `exit_after_s` passes); returns its figures.
    pub fn run(&mut self, stop: &AtomicBool) -> EmulatorStats {
        if self.cfg.realtime {
            let rt = crate::rt::RealtimeConfig {
                fifo_priority: 70,
                lock_memory: false,
                cpu: Some(-1),
                ..Default::default()
            };
            for w in crate::rt::enter_realtime(&rt).warnings {
                eprintln!("rig-emulator: {w}");
            }
        }
        // The configuration page is served while the emulator plays; dropped (stopped) at the end.
        let _http = match self.http.take() {
            Some(l) => match http::spawn(l, self.page.clone(), self.live.clone()) {
                Ok(s) => Some(s),
                Err(e) => {
                    eprintln!("rig-emulator: the HTTP configuration page could not start: {e}");
                    None
                }
            },
            None => None,
        };
        let start = Instant::now();
        let period = Duration::from_secs_f64(self.h);
        let mut last_report = start;
        while !stop.load(Ordering::Relaxed) {
            let now = Instant::now();
            if self.cfg.exit_after_s.is_some_and(|s| (now - start).as_secs_f64() >= s) {
                break;
            }
            if let Some(at) = self.cfg.faults.faults_after_s {
                let active = self.after(Some(at), now);
                if active && !self.outbox.active {
                    self.log(format_args!("faults active"));
                }
                self.outbox.active = active;
            }
            self.poll_rdt(now);
            self.poll_link(now);
            // Samples whose deadline start + k·h has passed.
            let due = ((now - start).as_secs_f64() / self.h) as u64 + 1;
            let behind = due.saturating_sub(self.k);
            if behind > 1 {
                self.stats.late_wakeups += 1;
            }
            self.stats.max_batch = self.stats.max_batch.max(behind);
            // Hopelessly behind (e.g. the process was stopped): skip rather than flood.
            if behind > 10_000 {
                self.k = due - 1;
            }
            while self.k < due {
                self.step(now);
            }
            let socks = (&self.rdt, &self.link);
            let next_packet = self.outbox.flush(socks, now);
            if now - last_report >= Duration::from_secs(10) {
                last_report = now;
                self.stats.elapsed_s = (now - start).as_secs_f64();
                eprintln!(
                    "rig-emulator: {:.0} s, {} samples ({:.1} Hz), {} records, {} late wake-ups",
                    self.stats.elapsed_s,
                    self.stats.steps,
                    self.stats.rate_hz(),
                    self.stats.records,
                    self.stats.late_wakeups
                );
            }
            let mut next = start + period.mul_f64(self.k as f64);
            if let Some(p) = next_packet {
                next = next.min(p);
            }
            // Wake at least every 2 ms to answer requests.
            next = next.min(Instant::now() + Duration::from_millis(2));
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            }
        }
        self.stop_stream();
        self.stats.elapsed_s = start.elapsed().as_secs_f64();
        self.stats.outbox = self.outbox.stats;
        self.stats
    }

    fn poll_rdt(&mut self, now: Instant) {
        let mut buf = [0u8; 64];
        loop {
            let (n, src) = match self.rdt.recv_from(&mut buf) {
                Ok(x) => x,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return,
                Err(_) => return,
            };
            if self.after(self.cfg.faults.stall_after_s, now) {
                continue; // a dead box answers nothing
            }
            let Ok(req) = RdtRequest::decode(&buf[..n]) else {
                self.stats.bad_requests += 1;
                continue;
            };
            match req.command {
                // Multi-unit streaming is real-time streaming synchronised across boxes; one
                // emulated box streams it like 0x0002, one record per datagram.
                RdtCommand::StartRealtime | RdtCommand::StartBuffered | RdtCommand::StartMultiUnit => {
                    self.flush_batch(now);
                    self.stream = Some(Stream {
                        client: src,
                        buffered: req.command == RdtCommand::StartBuffered,
                        remaining: (req.sample_count > 0).then_some(req.sample_count),
                        rdt_sequence: 0,
                    });
                    self.stream_epoch.get_or_insert(now);
                }
                RdtCommand::Stop => {
                    if self.stream.is_some_and(|s| s.client == src) {
                        self.stop_stream();
                    }
                }
                RdtCommand::SetSoftwareBias => {
                    self.bias = self.last.counts;
                    for (b, v) in self.live.bias.iter().zip(self.bias) {
                        b.store(v, Ordering::Relaxed);
                    }
                }
                RdtCommand::ResetThresholdLatch => self.set_latch(false),
                RdtCommand::Other(_) => self.stats.bad_requests += 1,
            }
        }
    }

    /// Sets or clears the monitor-condition latch (what the page and the status word show).
    fn set_latch(&mut self, on: bool) {
        if on && !self.latched {
            self.stats.latches += 1;
        }
        self.latched = on;
        self.live.latched.store(on, Ordering::Relaxed);
    }

    fn stop_stream(&mut self) {
        self.flush_batch(Instant::now());
        self.stream = None;
    }

    fn poll_link(&mut self, now: Instant) {
        let mut buf = [0u8; MAX_PACKET + 1];
        let f = &self.cfg.faults;
        let delay = if self.outbox.active { f.command_delay_ms } else { 0.0 };
        while let Ok((n, src)) = self.link.recv_from(&mut buf) {
            let due = now + Duration::from_secs_f64(delay * 1e-3);
            if self.inbox.len() < MAX_INBOX {
                self.inbox.push_back((due, buf[..n].to_vec(), src));
            }
        }
        // The command direction's delay: packets take effect (and are acknowledged) when due.
        while self.inbox.front().is_some_and(|(due, _, _)| *due <= now) {
            if let Some((_, bytes, src)) = self.inbox.pop_front() {
                self.on_link_packet(&bytes, src, now);
            }
        }
    }

    /// One runner packet on the link, taking effect now.
    fn on_link_packet(&mut self, bytes: &[u8], src: SocketAddr, now: Instant) {
        {
            let p = match Packet::decode(bytes) {
                Ok(p) => p,
                Err(link::LinkError::Checksum { .. }) => {
                    self.stats.link_checksum_errors += 1;
                    return;
                }
                Err(_) => {
                    self.stats.bad_requests += 1;
                    return;
                }
            };
            self.link_peer = Some(src);
            self.last_link_rx = Some(now);
            self.ack = (p.sequence, p.timestamp_ns);
            let t_last = self.k as f64 * self.h - self.h;
            match p.message {
                // A tripped watchdog is latched: only a RESET releases the surfaces.
                Message::Reset(_) => {
                    if self.watchdog {
                        self.log(format_args!("reset watchdog=0"));
                    }
                    self.watchdog = false;
                }
                _ if self.watchdog => {}
                Message::ServoCommand(c) if self.fc.is_none() => {
                    let keep = |x: f64, old: f64| if x.is_finite() { x } else { old };
                    let new = Surfaces { cav: keep(c.cav, self.cmd.cav), fin: keep(c.fin, self.cmd.fin) };
                    if new != self.cmd || !self.logged_servo {
                        self.logged_servo = true;
                        let n = u8::from(self.is_neutral(new));
                        // sent_us: the runner's own send time (the packet's timestamp, its clock).
                        self.log(format_args!(
                            "servo t={} cav={} fin={} neutral={n} sent_us={}",
                            c.t_s,
                            new.cav,
                            new.fin,
                            p.timestamp_ns / 1000
                        ));
                    }
                    self.cmd = new;
                    self.sim.command(t_last, self.cmd);
                }
                Message::GustCommand(g) => {
                    let new = Gust {
                        on: g.on,
                        amplitude: g.amplitude,
                        frequency_hz: g.frequency_hz,
                        phase_rad: 0.0,
                    };
                    if new != self.gust || !self.logged_gust {
                        self.logged_gust = true;
                        self.log(format_args!(
                            "gust t={} on={} frequency_hz={}",
                            g.t_s,
                            u8::from(g.on),
                            g.frequency_hz
                        ));
                    }
                    self.gust = new;
                    self.sim.set_gust(t_last + self.h, self.gust);
                }
                Message::State(s) => {
                    if let Some(fc) = &mut self.fc {
                        fc.state = Some((s, now));
                    }
                }
                _ => {}
            }
        }
    }

    /// One physics step: watchdog, flight-computer controller, sample, record, status.
    fn step(&mut self, now: Instant) {
        let t = self.k as f64 * self.h;
        let watchdog = Duration::from_millis(self.cfg.watchdog_ms);
        if !self.watchdog && self.last_link_rx.is_some_and(|at| now - at > watchdog) {
            self.watchdog = true;
            self.log(format_args!("watchdog neutral=1 gust=0"));
            self.cmd = self.trim.surfaces;
            self.gust = Gust::default();
            self.sim.command(t - self.h, self.cmd);
            self.sim.set_gust(t, self.gust);
        }
        let mut controller_fault = false;
        if let Some(fc) = &mut self.fc {
            let fresh = fc.state.filter(|(_, at)| now - *at < Duration::from_millis(100));
            controller_fault = fresh.is_none();
            if self.k.is_multiple_of(fc.every)
                && !self.watchdog
                && let Some((s, _)) = fresh
            {
                let want = self.trim.surfaces.cav + fc.cascade.step(s.theta_ref, s.theta, s.q);
                self.cmd = Surfaces { cav: limit(want, self.vehicle.cav_limit), fin: self.trim.surfaces.fin };
                self.sim.command(t - self.h, self.cmd);
            }
        }
        self.last = self.sim.read(t);
        self.k += 1;
        self.stats.steps += 1;
        self.ft_sequence = self.ft_sequence.wrapping_add(1);
        self.emit_record(now);
        if self.k.is_multiple_of(self.status_every)
            && let Some(peer) = self.link_peer
        {
            self.send_status(peer, t, controller_fault, now);
        }
    }

    fn emit_record(&mut self, now: Instant) {
        let Some(mut s) = self.stream else { return };
        if self.after(self.cfg.faults.stall_after_s, now) {
            if !self.logged_stall {
                self.logged_stall = true;
                self.log(format_args!("stall"));
            }
            return;
        }
        if self.in_loss_burst(now) {
            // The records are produced (the sequence advances) but never arrive.
            s.rdt_sequence = s.rdt_sequence.wrapping_add(1);
            self.stream = Some(s);
            self.outbox.stats.dropped += 1;
            return;
        }
        let mut counts = if self.after(self.cfg.faults.saturate_after_s, now) {
            [i32::MAX; 6]
        } else {
            std::array::from_fn(|i| self.last.counts[i].saturating_sub(self.bias[i]))
        };
        let f = &self.cfg.faults;
        for (after, n, axis) in [
            (f.overload_after_s, f.overload_n.unwrap_or(1000.0), 2),
            (f.bias_step_after_s, f.bias_step_n.unwrap_or(2.0), 0),
        ] {
            if self.after(after, now) {
                let add = (n * self.counts_per_force).round() as i64;
                counts[axis] = (i64::from(counts[axis]) + add).clamp(i32::MIN as i64, i32::MAX as i64) as i32;
            }
        }
        if let Some((axis, above)) = self.monitor
            && i64::from(counts[axis]).abs() > above
        {
            self.set_latch(true);
        }
        let mut status = if self.after(self.cfg.faults.bad_status_after_s, now) {
            self.cfg.faults.bad_status_word.unwrap_or(0x8000_0000)
        } else {
            0
        };
        if self.latched {
            status |= MONITOR_LATCH_STATUS;
        }
        self.live.status.store(status, Ordering::Relaxed);
        s.rdt_sequence = s.rdt_sequence.wrapping_add(1);
        let ft_sequence = if self.cfg.faults.frozen_ft_sequence { 0 } else { self.ft_sequence };
        let r = RdtRecord { rdt_sequence: s.rdt_sequence, ft_sequence, status, counts };
        self.batch.extend_from_slice(&r.encode());
        self.stats.records += 1;
        if let Some(n) = &mut s.remaining {
            *n -= 1;
        }
        let done = s.remaining == Some(0);
        self.stream = Some(s);
        if !s.buffered || done || self.batch.len() >= RECORD_LEN * self.cfg.records_per_packet {
            self.flush_batch(now);
        }
        if done {
            self.stream = None;
        }
    }

    fn flush_batch(&mut self, now: Instant) {
        if self.batch.is_empty() {
            return;
        }
        if let Some(s) = self.stream {
            let socks = (&self.rdt, &self.link);
            self.outbox.send(socks, Channel::Rdt, s.client, &self.batch, now);
        }
        self.batch.clear();
    }

    fn send_status(&mut self, peer: SocketAddr, t: f64, controller_fault: bool, now: Instant) {
        if self.after(self.cfg.faults.link_loss_after_s, now) {
            if !self.logged_link_loss {
                self.logged_link_loss = true;
                self.log(format_args!("link loss"));
            }
            return;
        }
        let mut status = 0;
        if self.watchdog {
            status |= fc_status::WATCHDOG;
        }
        if controller_fault {
            status |= fc_status::CONTROLLER_FAULT;
        }
        if self.after(self.cfg.faults.fc_status_after_s, now) {
            status |= self.cfg.faults.fc_status_bits.unwrap_or(0);
        }
        let mut pos = self.sim.surfaces();
        if self.after(self.cfg.faults.bad_position_after_s, now) {
            pos.cav = self.cfg.faults.bad_position_rad.unwrap_or(f64::NAN);
        }
        let amplitude = if self.gust.amplitude.is_finite() && self.gust.amplitude != 0.0 {
            self.gust.amplitude
        } else {
            self.cfg.sim.gust_amplitude_deg.to_radians()
        };
        let st = Status {
            t_s: t,
            status,
            mode: u8::from(self.fc.is_some()),
            ack_sequence: self.ack.0,
            echo_timestamp_ns: self.ack.1,
            cmd_cav: self.cmd.cav,
            cmd_fin: self.cmd.fin,
            pos_cav: pos.cav,
            pos_fin: pos.fin,
            gust_on: self.gust.on,
            gust_amplitude: if self.gust.on { amplitude } else { 0.0 },
            gust_frequency_hz: if self.gust.on { self.gust.frequency_hz } else { 0.0 },
            gust_angle: self.last.gust_angle,
            tunnel_speed_m_s: self.cfg.tunnel_speed_m_s.unwrap_or(self.vehicle.config.speed),
            watchdog_ms: self.cfg.watchdog_ms as f64,
        };
        self.link_sequence = self.link_sequence.wrapping_add(1);
        let nanos = u64::try_from((t * 1e9) as i128).unwrap_or(0);
        let p = Packet { sequence: self.link_sequence, timestamp_ns: nanos, message: Message::Status(st) };
        let mut buf = [0u8; MAX_PACKET];
        let n = p.encode(&mut buf);
        if self.after(self.cfg.faults.corrupt_after_s, now) {
            buf[link::HEADER_LEN + 1] ^= 0x5a;
            self.outbox.stats.corrupted += 1;
        }
        let socks = (&self.rdt, &self.link);
        self.outbox.send(socks, Channel::Link, peer, &buf[..n], now);
    }
}

/// An emulator running on its own thread; dropping it stops it.
pub struct EmulatorHandle {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<EmulatorStats>>,
    rdt: SocketAddr,
    link: SocketAddr,
    http: SocketAddr,
}

impl EmulatorHandle {
    /// The address of its HTTP configuration page.
    pub fn http_addr(&self) -> SocketAddr {
        self.http
    }

    /// The RDT address it answers on.
    pub fn rdt_addr(&self) -> SocketAddr {
        self.rdt
    }

    /// The link address it answers on.
    pub fn link_addr(&self) -> SocketAddr {
        self.link
    }

    /// Stops it and returns its figures.
    pub fn stop(mut self) -> EmulatorStats {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().and_then(|t| t.join().ok()).unwrap_or_default()
    }
}

impl Drop for EmulatorHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The `hssv rig-emulator` command: binds, prints `rdt_port=N link_port=M http_port=H` (and
/// the addresses) on stdout at once, then plays until `exit_after_s` or the process is killed.
pub fn serve(cfg: &EmulatorConfig, out: &mut dyn std::io::Write) -> Result<EmulatorStats> {
    let mut emu = Emulator::bind(cfg)?;
    let (r, l, h) = (emu.rdt_addr(), emu.link_addr(), emu.http_addr());
    let conditions = match cfg.conditions_port {
        Some(p) => {
            let ip: IpAddr = cfg.host.parse().map_err(|_| config_err("emulator: bad host"))?;
            let at = SocketAddr::new(ip, p);
            Some(crate::conditions::serve(at, cfg.conditions.clone())?)
        }
        None => None,
    };
    let conditions_said =
        conditions.as_ref().map_or_else(String::new, |c| format!(" conditions_port={}", c.addr().port()));
    let say = |out: &mut dyn std::io::Write| -> std::io::Result<()> {
        writeln!(
            out,
            "rdt_port={} link_port={} http_port={} rdt={r} link={l} http={h} rate_hz={}{conditions_said}",
            r.port(),
            l.port(),
            h.port(),
            cfg.rate_hz
        )?;
        out.flush()
    };
    say(out).map_err(|e| io("stdout", e))?;
    let stop = AtomicBool::new(false);
    Ok(emu.run(&stop))
}

/// Binds the configuration page's port: the configured one (an error if it cannot be bound),
/// else the box's port 80, or a free one when 80 is taken or not allowed or the RDT port is
/// picked freely (tests), with a warning.
fn bind_http(ip: IpAddr, cfg: &EmulatorConfig) -> Result<TcpListener> {
    match cfg.http_port {
        Some(p) => TcpListener::bind(SocketAddr::new(ip, p)).map_err(|e| io("HTTP port", e)),
        None if cfg.rdt_port == 0 => TcpListener::bind(SocketAddr::new(ip, 0)).map_err(|e| io("HTTP port", e)),
        None => TcpListener::bind(SocketAddr::new(ip, HTTP_PORT)).or_else(|e| {
            eprintln!("rig-emulator: HTTP port {HTTP_PORT} unavailable ({e}); serving the configuration page on a free port");
            TcpListener::bind(SocketAddr::new(ip, 0)).map_err(|e| io("HTTP port", e))
        }),
    }
}
