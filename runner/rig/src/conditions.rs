//! The tunnel's measured conditions (docs/model.md §14) from its data acquisition over
//! Modbus/TCP (docs/rig-protocol.md §8): speed, static pressure, water
//! temperature, cavity pressure and the cavity's state, and σ computed from them. The client
//! reads the input registers; a source that stops updating (its sequence register frozen past
//! `stale_after`), stops answering, or sends a non-finite value is a [`ConditionsError`],
//! never a held last value. [`serve`] is the emulator's side: a tunnel whose readings follow
//! their setpoints with a lag, drift, and step when a client writes a setpoint.

use model::error::config_err;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio_modbus::client::sync::Reader;
use tokio_modbus::client::sync::Writer;

/// Input registers the client reads, from address 0 (docs/rig-protocol.md).
pub const INPUT_REGISTERS: u16 = 10;
/// Holding registers of the setpoints, from address 0.
pub const HOLDING_REGISTERS: u16 = 7;
/// Status bit: the cavity is established (covers the body back to the fins).
pub const STATUS_CAVITY: u16 = 1;
/// Status bit: ventilation air is flowing.
pub const STATUS_VENTILATED: u16 = 2;

/// One reading of the tunnel's data acquisition, in SI units (°C for the water).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Conditions {
    pub speed_m_s: f64,
    pub static_pressure_pa: f64,
    pub water_temp_c: f64,
    pub cavity_pressure_pa: f64,
    pub cavity_established: bool,
    pub ventilated: bool,
    /// The acquisition's update counter (wraps at 2¹⁶).
    pub sequence: u16,
}

/// Why no conditions could be read, or why a reading cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConditionsError {
    #[error("tunnel conditions at {addr}: cannot connect: {source}")]
    Connect { addr: SocketAddr, source: std::io::Error },
    #[error("tunnel conditions at {addr}: {what}")]
    Protocol { addr: SocketAddr, what: String },
    #[error("tunnel conditions at {addr}: the source refused the request ({code})")]
    Exception { addr: SocketAddr, code: String },
    #[error("tunnel conditions: {field} is not a finite number ({value})")]
    NonFinite { field: &'static str, value: f64 },
    #[error("tunnel conditions: {got} registers, expected {expected}")]
    Short { got: usize, expected: usize },
    #[error("tunnel conditions at {addr}: no update for {for_s:.2} s (sequence {sequence} unchanged)")]
    Stale { addr: SocketAddr, for_s: f64, sequence: u16 },
    #[error("tunnel conditions: σ needs flow, but the speed is {speed_m_s} m/s")]
    NoFlow { speed_m_s: f64 },
}

fn f32_of(hi: u16, lo: u16) -> f64 {
    f64::from(f32::from_bits((u32::from(hi) << 16) | u32::from(lo)))
}

fn words_of(v: f64) -> [u16; 2] {
    let bits = (v as f32).to_bits();
    [(bits >> 16) as u16, bits as u16]
}

impl Conditions {
    /// Decodes the input registers (high word first); a non-finite value is refused by name.
    pub fn decode(words: &[u16]) -> Result<Self, ConditionsError> {
        let expected = usize::from(INPUT_REGISTERS);
        if words.len() != expected {
            return Err(ConditionsError::Short { got: words.len(), expected });
        }
        let value = |i: usize, field: &'static str| {
            let v = f32_of(words[i], words[i + 1]);
            if v.is_finite() { Ok(v) } else { Err(ConditionsError::NonFinite { field, value: v }) }
        };
        Ok(Self {
            speed_m_s: value(0, "speed_m_s")?,
            static_pressure_pa: value(2, "static_pressure_pa")?,
            water_temp_c: value(4, "water_temp_c")?,
            cavity_pressure_pa: value(6, "cavity_pressure_pa")?,
            cavity_established: words[8] & STATUS_CAVITY != 0,
            ventilated: words[8] & STATUS_VENTILATED != 0,
            sequence: words[9],
        })
    }

    /// The input registers of this reading.
    pub fn encode(&self) -> [u16; INPUT_REGISTERS as usize] {
        let mut w = [0u16; INPUT_REGISTERS as usize];
        for (i, v) in [self.speed_m_s, self.static_pressure_pa, self.water_temp_c, self.cavity_pressure_pa]
            .into_iter()
            .enumerate()
        {
            w[2 * i..2 * i + 2].copy_from_slice(&words_of(v));
        }
        w[8] = (u16::from(self.cavity_established) * STATUS_CAVITY)
            | (u16::from(self.ventilated) * STATUS_VENTILATED);
        w[9] = self.sequence;
        w
    }

    /// The cavitation number σ = (p_∞ − p_c) / (½ ρ V²) (docs/model.md §14), for water of
    /// density `rho_kg_m3`.
    pub fn sigma(&self, rho_kg_m3: f64) -> Result<f64, ConditionsError> {
        let q = 0.5 * rho_kg_m3 * self.speed_m_s * self.speed_m_s;
        if !(q.is_finite() && q > 0.0) {
            return Err(ConditionsError::NoFlow { speed_m_s: self.speed_m_s });
        }
        let s = (self.static_pressure_pa - self.cavity_pressure_pa) / q;
        if s.is_finite() { Ok(s) } else { Err(ConditionsError::NonFinite { field: "sigma", value: s }) }
    }
}

/// What a client writes to change the tunnel: the flow's speed and static pressure, the
/// cavity's pressure (ventilation), and whether the cavity is to be established.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    pub speed_m_s: f64,
    pub static_pressure_pa: f64,
    pub cavity_pressure_pa: f64,
    pub cavity: bool,
}

impl Setpoint {
    fn encode(&self) -> [u16; HOLDING_REGISTERS as usize] {
        let mut w = [0u16; HOLDING_REGISTERS as usize];
        for (i, v) in
            [self.speed_m_s, self.static_pressure_pa, self.cavity_pressure_pa].into_iter().enumerate()
        {
            w[2 * i..2 * i + 2].copy_from_slice(&words_of(v));
        }
        w[6] = u16::from(self.cavity);
        w
    }

    fn decode(w: &[u16]) -> Option<Self> {
        let sp = Self {
            speed_m_s: f32_of(w[0], w[1]),
            static_pressure_pa: f32_of(w[2], w[3]),
            cavity_pressure_pa: f32_of(w[4], w[5]),
            cavity: w[6] != 0,
        };
        let finite =
            [sp.speed_m_s, sp.static_pressure_pa, sp.cavity_pressure_pa].iter().all(|v| v.is_finite());
        (finite && sp.speed_m_s >= 0.0).then_some(sp)
    }
}

/// A Modbus/TCP client of the tunnel's data acquisition.
pub struct ConditionsClient {
    addr: SocketAddr,
    ctx: tokio_modbus::client::sync::Context,
    stale_after: Duration,
    last: Option<(u16, Instant)>,
}

impl ConditionsClient {
    /// Connects within `timeout`, which also bounds every request; a reading whose sequence
    /// has not moved for `stale_after` is [`ConditionsError::Stale`].
    pub fn connect(
        addr: SocketAddr,
        timeout: Duration,
        stale_after: Duration,
    ) -> Result<Self, ConditionsError> {
        let mut ctx = tokio_modbus::client::sync::tcp::connect_with_timeout(addr, Some(timeout))
            .map_err(|source| ConditionsError::Connect { addr, source })?;
        ctx.set_timeout(timeout);
        Ok(Self { addr, ctx, stale_after, last: None })
    }

    fn answer<T>(&self, r: tokio_modbus::Result<T>) -> Result<T, ConditionsError> {
        match r {
            Ok(Ok(v)) => Ok(v),
            Ok(Err(code)) => Err(ConditionsError::Exception { addr: self.addr, code: format!("{code:?}") }),
            Err(e) => Err(ConditionsError::Protocol { addr: self.addr, what: e.to_string() }),
        }
    }

    /// Reads the conditions now: refused when non-finite or when the source stopped updating.
    pub fn read(&mut self) -> Result<Conditions, ConditionsError> {
        let r = self.ctx.read_input_registers(0, INPUT_REGISTERS);
        let words = self.answer(r)?;
        let c = Conditions::decode(&words)?;
        let now = Instant::now();
        match self.last {
            Some((seq, since)) if seq == c.sequence => {
                let for_s = now.duration_since(since).as_secs_f64();
                if for_s > self.stale_after.as_secs_f64() {
                    return Err(ConditionsError::Stale { addr: self.addr, for_s, sequence: seq });
                }
            }
            _ => self.last = Some((c.sequence, now)),
        }
        Ok(c)
    }

    /// Writes new setpoints (the tunnel steps towards them).
    pub fn set(&mut self, sp: &Setpoint) -> Result<(), ConditionsError> {
        let r = self.ctx.write_multiple_registers(0, &sp.encode());
        self.answer(r)
    }
}

/// The emulated tunnel: where it starts, how it follows a setpoint, how it drifts, and the
/// faults it can play.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TunnelConfig {
    pub speed_m_s: f64,
    pub static_pressure_pa: f64,
    pub water_temp_c: f64,
    pub cavity_pressure_pa: f64,
    /// The cavity is established from the start.
    pub cavity: bool,
    /// Updates of the acquisition per second.
    pub rate_hz: f64,
    /// Time constant of the readings' first-order approach to a new setpoint, s.
    pub lag_s: f64,
    /// Amplitude of the speed's slow drift, m/s, and its period, s.
    pub drift_m_s: f64,
    pub drift_period_s: f64,
    /// Water warming, °C per hour.
    pub warming_c_per_h: f64,
    /// The acquisition stops updating after this many seconds (its sequence freezes).
    pub freeze_after_s: Option<f64>,
    /// The speed reads NaN after this many seconds.
    pub nan_after_s: Option<f64>,
}

impl Default for TunnelConfig {
    fn default() -> Self {
        Self {
            speed_m_s: 4.39,
            static_pressure_pa: 1500.0,
            water_temp_c: 20.0,
            cavity_pressure_pa: 536.0,
            cavity: true,
            rate_hz: 20.0,
            lag_s: 0.3,
            drift_m_s: 0.01,
            drift_period_s: 60.0,
            warming_c_per_h: 0.5,
            freeze_after_s: None,
            nan_after_s: None,
        }
    }
}

impl TunnelConfig {
    /// Refuses values the tunnel cannot play, naming the field.
    pub fn validate(&self) -> model::Result<()> {
        let positive =
            [("rate_hz", self.rate_hz), ("lag_s", self.lag_s), ("drift_period_s", self.drift_period_s)];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(config_err(format!("conditions.{name} must be a positive number, got {v}")));
            }
        }
        let finite = [
            ("speed_m_s", self.speed_m_s),
            ("static_pressure_pa", self.static_pressure_pa),
            ("water_temp_c", self.water_temp_c),
            ("cavity_pressure_pa", self.cavity_pressure_pa),
            ("drift_m_s", self.drift_m_s),
            ("warming_c_per_h", self.warming_c_per_h),
        ];
        for (name, v) in finite {
            if !v.is_finite() {
                return Err(config_err(format!("conditions.{name} must be a finite number, got {v}")));
            }
        }
        Ok(())
    }
}

/// The tunnel's state, advanced on each request by the updates that are due.
struct Tunnel {
    cfg: TunnelConfig,
    start: Instant,
    setpoint: Setpoint,
    /// The lagged values (speed, static pressure, cavity pressure) at update `updates`.
    state: [f64; 3],
    updates: u64,
}

impl Tunnel {
    fn new(cfg: TunnelConfig) -> Self {
        let setpoint = Setpoint {
            speed_m_s: cfg.speed_m_s,
            static_pressure_pa: cfg.static_pressure_pa,
            cavity_pressure_pa: cfg.cavity_pressure_pa,
            cavity: cfg.cavity,
        };
        let state = [cfg.speed_m_s, cfg.static_pressure_pa, cfg.cavity_pressure_pa];
        Self { cfg, start: Instant::now(), setpoint, state, updates: 0 }
    }

    /// Brings the state to now: one lag step per update due (frozen past `freeze_after_s`).
    fn advance(&mut self) {
        let mut t = self.start.elapsed().as_secs_f64();
        if let Some(f) = self.cfg.freeze_after_s {
            t = t.min(f);
        }
        let due = (t * self.cfg.rate_hz) as u64;
        let dt = 1.0 / self.cfg.rate_hz;
        let k = 1.0 - (-dt / self.cfg.lag_s).exp();
        let target =
            [self.setpoint.speed_m_s, self.setpoint.static_pressure_pa, self.setpoint.cavity_pressure_pa];
        // Past a hundred lag constants the state is at its target: the loop stays bounded.
        let steps =
            due.saturating_sub(self.updates).min((100.0 * self.cfg.lag_s * self.cfg.rate_hz) as u64 + 1);
        for _ in 0..steps {
            for (s, g) in self.state.iter_mut().zip(target) {
                *s += (g - *s) * k;
            }
        }
        self.updates = due;
    }

    fn reading(&mut self) -> Conditions {
        self.advance();
        let t = self.updates as f64 / self.cfg.rate_hz;
        let drift = self.cfg.drift_m_s * (std::f64::consts::TAU * t / self.cfg.drift_period_s).sin();
        let nan = self.cfg.nan_after_s.is_some_and(|n| t >= n);
        let speed = if nan { f64::NAN } else { self.state[0] + drift };
        Conditions {
            speed_m_s: speed,
            static_pressure_pa: self.state[1],
            water_temp_c: self.cfg.water_temp_c + self.cfg.warming_c_per_h * t / 3600.0,
            cavity_pressure_pa: self.state[2],
            cavity_established: self.setpoint.cavity,
            ventilated: self.setpoint.cavity,
            sequence: self.updates as u16,
        }
    }
}

struct Service(Arc<Mutex<Tunnel>>);

impl tokio_modbus::server::Service for Service {
    type Request = tokio_modbus::Request<'static>;
    type Response = tokio_modbus::Response;
    type Exception = tokio_modbus::ExceptionCode;
    type Future = std::future::Ready<Result<Self::Response, Self::Exception>>;

    fn call(&self, req: Self::Request) -> Self::Future {
        use tokio_modbus::{ExceptionCode, Request, Response};
        let Ok(mut tunnel) = self.0.lock() else {
            return std::future::ready(Err(ExceptionCode::ServerDeviceFailure));
        };
        let answer = match req {
            Request::ReadInputRegisters(0, n) if n == INPUT_REGISTERS => {
                Ok(Response::ReadInputRegisters(tunnel.reading().encode().to_vec()))
            }
            Request::ReadHoldingRegisters(0, n) if n == HOLDING_REGISTERS => {
                Ok(Response::ReadHoldingRegisters(tunnel.setpoint.encode().to_vec()))
            }
            Request::WriteMultipleRegisters(0, words) if words.len() == usize::from(HOLDING_REGISTERS) => {
                match Setpoint::decode(&words) {
                    Some(sp) => {
                        tunnel.advance();
                        tunnel.setpoint = sp;
                        Ok(Response::WriteMultipleRegisters(0, HOLDING_REGISTERS))
                    }
                    None => Err(ExceptionCode::IllegalDataValue),
                }
            }
            Request::ReadInputRegisters(..)
            | Request::ReadHoldingRegisters(..)
            | Request::WriteMultipleRegisters(..) => Err(ExceptionCode::IllegalDataAddress),
            _ => Err(ExceptionCode::IllegalFunction),
        };
        std::future::ready(answer)
    }
}

/// The emulated acquisition, serving until dropped.
pub struct ConditionsServer {
    addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ConditionsServer {
    /// The bound address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

impl Drop for ConditionsServer {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Serves the emulated tunnel's acquisition over Modbus/TCP on `addr` (port 0 picks one).
pub fn serve(addr: SocketAddr, cfg: TunnelConfig) -> model::Result<ConditionsServer> {
    cfg.validate()?;
    let io = |what: String| move |source| model::Error::Io { path: what, source };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .build()
        .map_err(io("conditions server".into()))?;
    let listener = rt
        .block_on(tokio::net::TcpListener::bind(addr))
        .map_err(io(format!("conditions server: cannot listen on {addr}")))?;
    let bound = listener.local_addr().map_err(io("conditions server".into()))?;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let tunnel = Arc::new(Mutex::new(Tunnel::new(cfg)));
    let thread = std::thread::Builder::new()
        .name("conditions".into())
        .spawn(move || {
            let server = tokio_modbus::server::tcp::Server::new(listener);
            let on_connected = |stream, peer| {
                let tunnel = tunnel.clone();
                std::future::ready(tokio_modbus::server::tcp::accept_tcp_connection(
                    stream,
                    peer,
                    move |_| Ok(Some(Service(tunnel.clone()))),
                ))
            };
            let abort = async {
                let _ = stopped.await;
            };
            let _ = rt.block_on(server.serve_until(&on_connected, |_e| {}, abort));
        })
        .map_err(io("conditions server's thread".into()))?;
    Ok(ConditionsServer { addr: bound, stop: Some(stop), thread: Some(thread) })
}

/// Where the tunnel's data acquisition is and how the runner reads it (`[rig.conditions]`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConditionsConfig {
    /// IP address of the acquisition (no host names: no DNS on the rig network).
    pub host: String,
    /// Its Modbus/TCP port (default 502).
    #[serde(default = "default_modbus_port")]
    pub port: u16,
    /// Bound of the connection and of every request, ms (default 500).
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u64,
    /// The source is stopped when its update counter has not moved for this long, ms (default 1000).
    #[serde(default = "default_stale_ms")]
    pub stale_ms: u64,
    /// One reading every this long while waiting for the preconditions and during a run, ms
    /// (default 100).
    #[serde(default = "default_period_ms")]
    pub period_ms: u64,
}

fn default_modbus_port() -> u16 {
    502
}
fn default_timeout_ms() -> u64 {
    500
}
fn default_stale_ms() -> u64 {
    1000
}
fn default_period_ms() -> u64 {
    100
}

impl ConditionsConfig {
    /// The acquisition's address, or an error naming the field.
    pub fn addr(&self) -> model::Result<SocketAddr> {
        let ip: std::net::IpAddr = self.host.trim().parse().map_err(|_| {
            config_err(format!(
                "conditions.host must be an IP address like 192.168.1.20, got '{}'",
                self.host
            ))
        })?;
        if self.port == 0 || ip.is_unspecified() || ip.is_multicast() {
            return Err(config_err(format!(
                "conditions: {}:{} is not a device's address",
                self.host, self.port
            )));
        }
        Ok(SocketAddr::new(ip, self.port))
    }

    /// Checks every value, naming the field.
    pub fn validate(&self) -> model::Result<()> {
        self.addr()?;
        for (name, v, lo, hi) in [
            ("conditions.timeout_ms", self.timeout_ms, 1, 10_000),
            ("conditions.stale_ms", self.stale_ms, 1, 60_000),
            ("conditions.period_ms", self.period_ms, 10, 10_000),
        ] {
            if !(lo..=hi).contains(&v) {
                return Err(config_err(format!("{name} must be {lo} to {hi} ms, got {v}")));
            }
        }
        Ok(())
    }

    /// Connects to the acquisition with this configuration's bounds.
    pub fn connect(&self) -> Result<ConditionsClient, ConditionsError> {
        let addr = self.addr().map_err(|what| ConditionsError::Protocol {
            addr: SocketAddr::from(([0, 0, 0, 0], self.port)),
            what: what.to_string(),
        })?;
        ConditionsClient::connect(
            addr,
            Duration::from_millis(self.timeout_ms),
            Duration::from_millis(self.stale_ms),
        )
    }

    /// The period of the readings.
    pub fn period(&self) -> Duration {
        Duration::from_millis(self.period_ms)
    }
}

/// A closed range of one measured value.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Band {
    pub min: f64,
    pub max: f64,
}

impl Band {
    fn holds(&self, v: f64) -> bool {
        (self.min..=self.max).contains(&v)
    }
}

/// The conditions a rig run needs (docs/model.md §14): speed and σ within their bands, the
/// cavity established, all of it steady for `steady_s`. The gate waits up to `wait_s` for
/// them, then refuses with the figures; leaving them during the run is an event, and aborts
/// the run when `abort_outside` says so.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Preconditions {
    pub speed_m_s: Option<Band>,
    pub sigma: Option<Band>,
    /// The cavity must be established (its status bit).
    pub cavity_established: bool,
    /// How long the conditions must have held before the run starts, s (default 0).
    pub steady_s: f64,
    /// How long the gate waits for them, s (default 30).
    pub wait_s: f64,
    /// Leaving the preconditions during the run aborts it (default false: an event only).
    pub abort_outside: bool,
}

impl Default for Preconditions {
    fn default() -> Self {
        Self {
            speed_m_s: None,
            sigma: None,
            cavity_established: false,
            steady_s: 0.0,
            wait_s: 30.0,
            abort_outside: false,
        }
    }
}

/// Longest wait for the preconditions, s (an hour: beyond it a session is not waiting, it is stuck).
pub const MAX_WAIT_S: f64 = 3600.0;

impl Preconditions {
    /// Checks every value, naming the field.
    pub fn validate(&self) -> model::Result<()> {
        for (name, band) in [("speed_m_s", self.speed_m_s), ("sigma", self.sigma)] {
            if let Some(b) = band
                && !(b.min.is_finite() && b.max.is_finite() && b.min >= 0.0 && b.min <= b.max)
            {
                return Err(config_err(format!(
                    "preconditions.{name} must have 0 <= min <= max, both finite, got {} to {}",
                    b.min, b.max
                )));
            }
        }
        for (name, v) in [("wait_s", self.wait_s), ("steady_s", self.steady_s)] {
            if !(v.is_finite() && (0.0..=MAX_WAIT_S).contains(&v)) {
                return Err(config_err(format!("preconditions.{name} must be 0 to {MAX_WAIT_S} s, got {v}")));
            }
        }
        if self.steady_s > self.wait_s {
            return Err(config_err(format!(
                "preconditions.steady_s ({} s) must be at most wait_s ({} s): the wait could never end in a run",
                self.steady_s, self.wait_s
            )));
        }
        Ok(())
    }

    /// Why `r` is outside the preconditions (every reason, joined), or None when inside.
    pub fn outside(&self, r: &Reading) -> Option<String> {
        let mut why = Vec::new();
        if let Some(b) = self.speed_m_s
            && !b.holds(r.conditions.speed_m_s)
        {
            why.push(format!("speed {:.3} m/s is outside {}–{} m/s", r.conditions.speed_m_s, b.min, b.max));
        }
        if let Some(b) = self.sigma
            && !b.holds(r.sigma)
        {
            why.push(format!("σ {:.4} is outside {}–{}", r.sigma, b.min, b.max));
        }
        if self.cavity_established && !r.conditions.cavity_established {
            why.push("the cavity is not established".into());
        }
        (!why.is_empty()).then(|| why.join("; "))
    }
}

/// One reading with its wall-clock time and σ.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Reading {
    /// When it was read, ms since the Unix epoch.
    pub at_unix_ms: i64,
    pub conditions: Conditions,
    pub sigma: f64,
}

impl std::fmt::Display for Reading {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = &self.conditions;
        write!(
            f,
            "V = {:.3} m/s, p∞ = {:.0} Pa, p_c = {:.0} Pa, T_w = {:.2} °C, σ = {:.4}, cavity {}",
            c.speed_m_s,
            c.static_pressure_pa,
            c.cavity_pressure_pa,
            c.water_temp_c,
            self.sigma,
            if c.cavity_established { "established" } else { "not established" }
        )
    }
}

fn unix_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

impl ConditionsClient {
    /// Reads the conditions now with σ for water of density `rho_kg_m3`.
    pub fn reading(&mut self, rho_kg_m3: f64) -> Result<Reading, ConditionsError> {
        let conditions = self.read()?;
        Ok(Reading { at_unix_ms: unix_ms(), sigma: conditions.sigma(rho_kg_m3)?, conditions })
    }
}

/// Why the gate did not let a run start on the measured conditions.
#[derive(Debug, thiserror::Error)]
pub enum Unmet {
    #[error("pre-run gate refused the rig run: {0}")]
    Source(#[from] ConditionsError),
    #[error(
        "pre-run gate refused the rig run: the tunnel conditions were not within the preconditions for {steady_s} s in {waited_s:.1} s of waiting: {why} (last reading: {last})"
    )]
    OutOfBand { waited_s: f64, steady_s: f64, why: String, last: Box<Reading> },
    #[error("pre-run gate: the wait for the tunnel conditions was stopped after {waited_s:.1} s")]
    Stopped { waited_s: f64 },
}

/// Reads the conditions every `period` until they have been within `pre` for its `steady_s`
/// (the reading that ends the wait is returned), for at most its `wait_s`; a source fault
/// ends the wait at once, and `stopped` (polled between readings) ends it as the operator's.
pub fn await_preconditions(
    client: &mut ConditionsClient,
    pre: &Preconditions,
    rho_kg_m3: f64,
    period: Duration,
    stopped: &dyn Fn() -> bool,
) -> Result<Reading, Unmet> {
    let start = Instant::now();
    let wait = Duration::from_secs_f64(pre.wait_s);
    let mut inside_since: Option<Instant> = None;
    loop {
        let r = client.reading(rho_kg_m3)?;
        let now = Instant::now();
        match pre.outside(&r) {
            None => {
                let since = *inside_since.get_or_insert(now);
                if now.duration_since(since).as_secs_f64() >= pre.steady_s {
                    return Ok(r);
                }
            }
            Some(why) => {
                inside_since = None;
                if now.duration_since(start) >= wait {
                    return Err(Unmet::OutOfBand {
                        waited_s: now.duration_since(start).as_secs_f64(),
                        steady_s: pre.steady_s,
                        why,
                        last: Box::new(r),
                    });
                }
            }
        }
        if now.duration_since(start) >= wait + Duration::from_secs_f64(pre.steady_s) {
            // In band but not yet steady when the wait is over: refused as not steady.
            return Err(Unmet::OutOfBand {
                waited_s: now.duration_since(start).as_secs_f64(),
                steady_s: pre.steady_s,
                why: "the conditions did not stay within the preconditions long enough".into(),
                last: Box::new(r),
            });
        }
        if stopped() {
            return Err(Unmet::Stopped { waited_s: start.elapsed().as_secs_f64() });
        }
        std::thread::sleep(period);
    }
}

/// What the sampler of a run's conditions reports, in the order it saw it.
#[derive(Clone, Debug, PartialEq)]
pub enum Sampled {
    Reading(Reading),
    /// The source failed (a read error, a non-finite value, a stopped counter); `at_unix_ms`
    /// of the failed attempt. Reported once until a reading succeeds again.
    Fault {
        at_unix_ms: i64,
        message: String,
    },
    /// The source answers again after a fault.
    Restored {
        at_unix_ms: i64,
    },
    /// The conditions left the preconditions (why), or came back (None).
    Band {
        at_unix_ms: i64,
        outside: Option<String>,
    },
}

/// Reads a run's conditions on its own thread, every `period`, until dropped: the loop never
/// waits on it (its readings go into a bounded channel, the drainer takes them when it can).
pub struct Sampler {
    rx: std::sync::mpsc::Receiver<Sampled>,
    stop: Option<std::sync::mpsc::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
    dropped: Arc<std::sync::atomic::AtomicU64>,
}

impl Sampler {
    /// Starts sampling with `client` (reconnecting through `cfg` after a connection fault);
    /// at most `capacity` reports wait to be taken, later ones are counted as dropped.
    pub fn start(
        mut client: Option<ConditionsClient>,
        cfg: ConditionsConfig,
        rho_kg_m3: f64,
        pre: Option<Preconditions>,
        capacity: usize,
    ) -> model::Result<Self> {
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity.max(1));
        let (stop, stopped) = std::sync::mpsc::channel::<()>();
        let dropped = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let lost = dropped.clone();
        let period = cfg.period();
        let thread = std::thread::Builder::new()
            .name("conditions-sampler".into())
            .spawn(move || {
                let send = |m: Sampled| {
                    if tx.try_send(m).is_err() {
                        lost.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                };
                let (mut faulted, mut outside) = (false, None::<String>);
                loop {
                    let c = match client.take() {
                        Some(c) => Ok(c),
                        None => cfg.connect(),
                    };
                    let got = c.and_then(|mut c| {
                        let r = c.reading(rho_kg_m3);
                        // A protocol or connection fault drops the connection; the next
                        // reading reconnects.
                        if !matches!(
                            r,
                            Err(ConditionsError::Protocol { .. } | ConditionsError::Connect { .. })
                        ) {
                            client = Some(c);
                        }
                        r
                    });
                    match got {
                        Ok(r) => {
                            if std::mem::take(&mut faulted) {
                                send(Sampled::Restored { at_unix_ms: r.at_unix_ms });
                            }
                            if let Some(pre) = &pre {
                                let now = pre.outside(&r);
                                if now != outside && (now.is_none() || outside.is_none()) {
                                    send(Sampled::Band { at_unix_ms: r.at_unix_ms, outside: now.clone() });
                                }
                                outside = now;
                            }
                            send(Sampled::Reading(r));
                        }
                        Err(e) => {
                            if !std::mem::replace(&mut faulted, true) {
                                send(Sampled::Fault { at_unix_ms: unix_ms(), message: e.to_string() });
                            }
                        }
                    }
                    match stopped.recv_timeout(period) {
                        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
                        _ => break,
                    }
                }
            })
            .map_err(|source| model::Error::Io { path: "conditions sampler's thread".into(), source })?;
        Ok(Self { rx, stop: Some(stop), thread: Some(thread), dropped })
    }

    /// The next report waiting, if any (never blocks).
    pub fn try_next(&self) -> Option<Sampled> {
        self.rx.try_recv().ok()
    }

    /// Stops the thread and returns what it reported since the last [`Sampler::try_next`],
    /// and how many reports found the channel full.
    pub fn finish(mut self) -> (Vec<Sampled>, u64) {
        self.stop.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let rest = self.rx.try_iter().collect();
        (rest, self.dropped.load(std::sync::atomic::Ordering::Relaxed))
    }
}

impl Drop for Sampler {
    fn drop(&mut self) {
        self.stop.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn local() -> SocketAddr {
        "127.0.0.1:0".parse().unwrap()
    }

    #[test]
    fn a_reading_round_trips_and_sigma_is_the_pressure_difference_over_the_dynamic_pressure() {
        let c = Conditions {
            speed_m_s: 4.39,
            static_pressure_pa: 1500.0,
            water_temp_c: 20.0,
            cavity_pressure_pa: 536.0,
            cavity_established: true,
            ventilated: false,
            sequence: 7,
        };
        let back = Conditions::decode(&c.encode()).unwrap();
        assert!((back.speed_m_s - 4.39).abs() < 1e-6 && back.cavity_established && !back.ventilated);
        let sigma = back.sigma(1000.0).unwrap();
        assert!((sigma - 964.0 / 9636.05).abs() < 1e-5, "{sigma}");
        assert!(matches!(
            Conditions { speed_m_s: 0.0, ..c }.sigma(1000.0),
            Err(ConditionsError::NoFlow { .. })
        ));
        let mut w = c.encode();
        w[4..6].copy_from_slice(&words_of(f64::NAN));
        assert!(matches!(
            Conditions::decode(&w),
            Err(ConditionsError::NonFinite { field: "water_temp_c", .. })
        ));
        assert!(matches!(Conditions::decode(&w[..9]), Err(ConditionsError::Short { got: 9, .. })));
    }

    #[test]
    fn the_emulated_tunnel_steps_to_a_written_setpoint_and_a_frozen_source_is_stale() {
        let cfg = TunnelConfig {
            lag_s: 0.05,
            drift_m_s: 0.0,
            rate_hz: 200.0,
            freeze_after_s: Some(1.0),
            ..Default::default()
        };
        let server = serve(local(), cfg).unwrap();
        let mut c =
            ConditionsClient::connect(server.addr(), Duration::from_secs(2), Duration::from_millis(300))
                .unwrap();
        let first = c.read().unwrap();
        assert!((first.speed_m_s - 4.39).abs() < 1e-3, "{first:?}");
        c.set(&Setpoint {
            speed_m_s: 4.0,
            static_pressure_pa: 1500.0,
            cavity_pressure_pa: 536.0,
            cavity: true,
        })
        .unwrap();
        // The reading reaches the new speed within a few lag constants (bounded wait).
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            let r = c.read().unwrap();
            if (r.speed_m_s - 4.0).abs() < 1e-3 {
                break;
            }
            assert!(Instant::now() < deadline, "the speed did not step: {r:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
        // Past freeze_after_s the sequence stops: within the stale bound, a stated fault.
        let deadline = Instant::now() + Duration::from_secs(5);
        let err = loop {
            match c.read() {
                Err(e) => break e,
                Ok(_) => assert!(Instant::now() < deadline, "the frozen source was never stale"),
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        assert!(matches!(err, ConditionsError::Stale { .. }), "{err}");
        // A bad setpoint is refused by the source.
        let bad = c.set(&Setpoint {
            speed_m_s: -1.0,
            static_pressure_pa: 0.0,
            cavity_pressure_pa: 0.0,
            cavity: false,
        });
        assert!(matches!(bad, Err(ConditionsError::Exception { .. })), "{bad:?}");
    }

    #[test]
    fn a_nan_from_the_source_and_a_source_that_went_away_are_errors() {
        let cfg = TunnelConfig { nan_after_s: Some(0.0), ..Default::default() };
        let server = serve(local(), cfg).unwrap();
        let mut c =
            ConditionsClient::connect(server.addr(), Duration::from_secs(2), Duration::from_secs(1)).unwrap();
        assert!(matches!(c.read(), Err(ConditionsError::NonFinite { field: "speed_m_s", .. })));
        drop(server);
        assert!(c.read().is_err(), "a closed source is an error, not the last value");
        assert!(
            TunnelConfig { rate_hz: 0.0, ..Default::default() }
                .validate()
                .unwrap_err()
                .to_string()
                .contains("rate_hz")
        );
    }

    #[test]
    fn the_gate_refuses_conditions_outside_the_band_with_the_figures_and_the_sampler_states_a_fault() {
        let server = serve(local(), TunnelConfig { nan_after_s: Some(1.0), ..Default::default() }).unwrap();
        let cfg = ConditionsConfig {
            host: "127.0.0.1".into(),
            port: server.addr().port(),
            timeout_ms: 1000,
            stale_ms: 1000,
            period_ms: 20,
        };
        cfg.validate().unwrap();
        let mut c = cfg.connect().unwrap();
        let band = |min, max| Some(Band { min, max });
        let pre = Preconditions { speed_m_s: band(4.0, 4.2), wait_s: 0.2, ..Default::default() };
        let err = await_preconditions(&mut c, &pre, 1000.0, cfg.period(), &|| false).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("is outside 4–4.2 m/s") && text.contains("last reading: V = 4.3"), "{text}");
        let ok = Preconditions { speed_m_s: band(4.3, 4.5), cavity_established: true, ..Default::default() };
        let r = await_preconditions(&mut c, &ok, 1000.0, cfg.period(), &|| false).unwrap();
        assert!((r.sigma - 0.1).abs() < 0.01, "{r}");
        // Past 1 s the speed reads NaN: the sampler says so once, never a held value.
        let s = Sampler::start(Some(c), cfg, 1000.0, Some(ok), 1000).unwrap();
        let deadline = Instant::now() + Duration::from_secs(5);
        let fault = loop {
            match s.try_next() {
                Some(Sampled::Fault { message, .. }) => break message,
                Some(_) => {}
                None => {
                    assert!(Instant::now() < deadline, "no fault was reported");
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
        };
        assert!(fault.contains("speed_m_s is not a finite number"), "{fault}");
        let (rest, _) = s.finish();
        assert!(rest.iter().all(|m| !matches!(m, Sampled::Reading(_) | Sampled::Fault { .. })), "{rest:?}");
        let bad = Preconditions { steady_s: 10.0, wait_s: 5.0, ..Default::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("steady_s"));
        let bad = Preconditions { sigma: band(0.2, 0.1), ..Default::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("preconditions.sigma"));
    }
}
