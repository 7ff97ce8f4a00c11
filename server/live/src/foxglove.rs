//! The Foxglove WebSocket protocol (`foxglove.websocket.v1`) on `/api/v1/foxglove`, so the
//! Foxglove app attaches to a running server as to any live robot.
//!
//! Every running run has three channels, `/run/ID/sample`, `/run/ID/prediction` and
//! `/run/ID/events`, advertised when it starts and unadvertised when it ends; `/current/…`
//! carries the same messages of the *current* run (the newest running real-time run — the
//! rig's, or a paced simulation someone watches — else the newest running run), so an
//! operator keeps one layout all session. Schemas, encodings and message bodies are the
//! recorder's (`record`: CDR with `ros2msg` schemas for samples and predictions, JSON
//! `foxglove.Log` for events), and so is the clock: the log time is the run's start on the
//! wall clock, as the recording's `run` record holds it, plus the message's time from the
//! start. A live message is byte for byte what the MCAP file stores, with the same log
//! time. Run starts, ends and safety trips are status messages.
//!
//! Backpressure: the run's forwarder (`hub.rs`) publishes each message once into a bounded
//! broadcast; each connection decimates its subscriptions to `limits.live_default_rate_hz`
//! and `try_send`s into its own bounded queue, which one writer task drains into the socket.
//! A slow client loses messages, never the loop or another client: every one is counted
//! (`hssv_telemetry_dropped_frames_total{stream="foxglove",channel=…}`, and per connection
//! and topic in the warning status message the client gets once its queue has room). A
//! run's last messages reach a connection before its channels are withdrawn, and `/current/`
//! carries what was current when it was published, so a run that outpaces the wall clock
//! loses nothing to a fast client. When a run's telemetry ends, every connection gets, after
//! the run's last message and the report of what it lost, an info status with what was
//! published ("run N telemetry ended: S samples, P predictions, E events published"): a
//! client can check that what it got and was told it lost add up.
//!
//! The official `foxglove` crate is not used: its server binds a listener of its own (no axum
//! route, so no `authorize` middleware and no `?token=`), negotiates the `foxglove.sdk.v1`
//! subprotocols rather than `foxglove.websocket.v1`, and publishes through its own typed
//! channels instead of the recorder's schemas.

use crate::counters::Counters;
use crate::revoked::Revoked;
use crate::time::now_us;
use axum::body::Bytes;
use axum::extract::ws::{CloseFrame, Message, WebSocket};
use futures_util::{SinkExt, StreamExt};
use record::{self, Level};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicI64, AtomicU32, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use tokio::sync::{broadcast, mpsc, watch};

/// The WebSocket subprotocol of the Foxglove WebSocket protocol, version 1.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Messages the frame broadcast keeps for connections that fall behind.
const FRAME_BROADCAST: usize = 4096;
/// Advertisements and status messages kept for connections that fall behind.
const EVENT_BROADCAST: usize = 1024;
/// Messages queued for one client's socket before its messages are dropped.
const CLIENT_QUEUE: usize = 512;
/// How long a closing connection may take to flush its queue.
const CLOSE_GRACE: std::time::Duration = std::time::Duration::from_secs(2);
/// Channel ids of the current-run set; a run's channels start above them.
const CURRENT_BASE: u32 = 1;
/// The first channel id given to a run.
const FIRST_RUN_BASE: u32 = 16;
/// Opcode of a binary messageData frame.
const MESSAGE_DATA: u8 = 0x01;

/// One of the three channels of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kind {
    Sample = 0,
    Prediction = 1,
    Events = 2,
}

const KINDS: [Kind; 3] = [Kind::Sample, Kind::Prediction, Kind::Events];

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Sample => "sample",
            Kind::Prediction => "prediction",
            Kind::Events => "events",
        }
    }
}

/// One message of a run, encoded once for every connection.
#[derive(Debug)]
pub struct Frame {
    pub run: i64,
    pub kind: Kind,
    /// Run time, s (decimation).
    pub t: f64,
    /// Wall-clock log time, ns since the Unix epoch.
    pub log_ns: u64,
    /// The body, as recorded.
    pub payload: Bytes,
    /// Whether the run was the current run when the message was published (set by
    /// [`FoxHub::publish`]): `/current/` subscriptions take it by this, not by what is
    /// current when a connection gets to it.
    pub current: bool,
}

/// What every connection must hear about: channels coming and going, status messages.
#[derive(Clone, Debug)]
enum Event {
    Advertise(i64),
    Unadvertise(i64),
    Status(Level, String),
    /// A run's telemetry ended: the messages published of each kind (in [`KINDS`] order).
    Ended(i64, [u64; 3]),
}

#[derive(Clone, Copy, Debug)]
struct RunChannels {
    base: u32,
    realtime: bool,
    /// Start order: the newest run has the highest.
    order: u64,
}

/// The Foxglove side of the live hub: running runs' channels, the current run, the broadcasts.
pub struct FoxHub {
    runs: Mutex<BTreeMap<i64, RunChannels>>,
    /// The current run, or -1.
    current: AtomicI64,
    next_base: AtomicU32,
    order: AtomicU64,
    frames: broadcast::Sender<Arc<Frame>>,
    events: broadcast::Sender<Event>,
    /// Open Foxglove connections: runs that nobody watches skip encoding their messages.
    clients: Arc<AtomicUsize>,
    /// The fan-out's counters (connections, messages lost per channel).
    counters: Arc<Counters>,
    schemas: [String; 3],
}

impl Default for FoxHub {
    fn default() -> Self {
        Self::new(Arc::default())
    }
}

impl FoxHub {
    /// A Foxglove side counting into `counters` (the live hub's own).
    pub fn new(counters: Arc<Counters>) -> Self {
        Self {
            counters,
            runs: Mutex::new(BTreeMap::new()),
            current: AtomicI64::new(-1),
            next_base: AtomicU32::new(FIRST_RUN_BASE),
            order: AtomicU64::new(0),
            frames: broadcast::channel(FRAME_BROADCAST).0,
            events: broadcast::channel(EVENT_BROADCAST).0,
            clients: Arc::new(AtomicUsize::new(0)),
            schemas: [
                record::ros2msg(&record::SAMPLE),
                record::ros2msg(&record::PREDICTION),
                record::LOG_JSON_SCHEMA.to_string(),
            ],
        }
    }

    fn runs(&self) -> std::sync::MutexGuard<'_, BTreeMap<i64, RunChannels>> {
        self.runs.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Whether any Foxglove client is connected (else nothing is encoded for it).
    pub fn active(&self) -> bool {
        self.clients.load(Ordering::Relaxed) > 0
    }

    /// The connection count, shared with a run's sink.
    pub fn clients(&self) -> Arc<AtomicUsize> {
        self.clients.clone()
    }

    /// A run started: its channels are advertised and it may become the current run.
    pub fn run_started(&self, run: i64, realtime: bool) {
        {
            let mut runs = self.runs();
            if runs.contains_key(&run) {
                return;
            }
            let base = self.next_base.fetch_add(KINDS.len() as u32, Ordering::Relaxed);
            let order = self.order.fetch_add(1, Ordering::Relaxed);
            runs.insert(run, RunChannels { base, realtime, order });
        }
        let _ = self.events.send(Event::Advertise(run));
        self.pick_current();
    }

    /// A run's telemetry ended: its channels are unadvertised.
    pub fn run_ended(&self, run: i64) {
        if self.runs().remove(&run).is_none() {
            return;
        }
        let _ = self.events.send(Event::Unadvertise(run));
        self.pick_current();
    }

    /// The current run: the newest running real-time run, else the newest running run.
    fn pick_current(&self) {
        let next = {
            let runs = self.runs();
            let newest =
                |rt: bool| runs.iter().filter(|(_, c)| c.realtime || !rt).max_by_key(|(_, c)| c.order);
            newest(true).or_else(|| newest(false)).map_or(-1, |(id, _)| *id)
        };
        let before = self.current.swap(next, Ordering::Relaxed);
        if before != next && next >= 0 {
            self.status(Level::Info, format!("current run is now run {next} (/current/* channels)"));
        }
    }

    /// The current run, if any.
    pub fn current(&self) -> Option<i64> {
        let c = self.current.load(Ordering::Relaxed);
        (c >= 0).then_some(c)
    }

    fn status(&self, level: Level, message: String) {
        let _ = self.events.send(Event::Status(level, message));
    }

    /// A run's status change (`running`, a final status, its verdict), as a status message
    /// (starts and ends only).
    pub fn publish_status(&self, run: i64, status: &str, verdict: Option<&str>) {
        let level = match (status, verdict) {
            ("running", _) | ("done", Some("pass")) => Level::Info,
            ("done", Some("error")) | ("aborted", _) => Level::Error,
            ("done", _) | ("cancelled" | "interrupted", _) => Level::Warning,
            _ => return,
        };
        let what = if status == "running" { "started".to_string() } else { format!("ended: {status}") };
        let verdict = verdict.map(|v| format!(" (verdict {v})")).unwrap_or_default();
        self.status(level, format!("run {run} {what}{verdict}"));
    }

    /// A run's telemetry ended with `published` messages of each kind: every connection
    /// hears it after the run's last message and its own report of what it lost.
    fn telemetry_ended(&self, run: i64, published: [u64; 3]) {
        let _ = self.events.send(Event::Ended(run, published));
    }

    /// A safety trip, as an error status message (the run's `/events` carry it too).
    pub fn trip(&self, run: i64, t: f64, reason: &str) {
        self.status(Level::Error, format!("run {run} tripped at t = {t:.3} s: {reason}"));
    }

    /// Publishes one message of a run (its forwarder calls this; never waits).
    pub fn publish(&self, mut frame: Frame) {
        frame.current = self.current() == Some(frame.run);
        let _ = self.frames.send(Arc::new(frame));
    }

    /// The advertisement of a run's channels (or the current set's with `run` None).
    fn channels(&self, run: Option<i64>, base: u32) -> Vec<Channel> {
        KINDS
            .iter()
            .map(|k| {
                let (topic, schema_name, encoding, schema_encoding) = match k {
                    Kind::Sample => {
                        (record::SAMPLE.topic, record::SAMPLE.schema, record::CDR, record::ROS2MSG)
                    }
                    Kind::Prediction => {
                        (record::PREDICTION.topic, record::PREDICTION.schema, record::CDR, record::ROS2MSG)
                    }
                    Kind::Events => (record::EVENTS_TOPIC, record::LOG_SCHEMA, "json", "jsonschema"),
                };
                let prefix = match run {
                    Some(id) => format!("/run/{id}"),
                    None => "/current".to_string(),
                };
                Channel {
                    id: base + *k as u32,
                    topic: format!("{prefix}{topic}"),
                    encoding: encoding.into(),
                    schema_name: schema_name.into(),
                    schema: self.schemas[*k as usize].clone(),
                    schema_encoding: schema_encoding.into(),
                }
            })
            .collect()
    }
}

/// `serverInfo`: the first message of every connection.
#[derive(Debug, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct ServerInfo {
    pub op: String,
    pub name: String,
    /// Optional protocol features this server has: none (no client publishing, parameters,
    /// services, assets or simulated time; live data is on the wall clock).
    pub capabilities: Vec<String>,
    /// Encodings a client may publish in: none (clients only watch).
    pub supported_encodings: Vec<String>,
    pub metadata: HashMap<String, String>,
    pub session_id: String,
}

/// One advertised channel.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Channel {
    pub id: u32,
    pub topic: String,
    pub encoding: String,
    pub schema_name: String,
    pub schema: String,
    pub schema_encoding: String,
}

/// `advertise`.
#[derive(Debug, Serialize, Deserialize)]
pub struct Advertise {
    pub op: String,
    pub channels: Vec<Channel>,
}

/// `unadvertise`.
#[derive(Debug, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Unadvertise {
    pub op: String,
    pub channel_ids: Vec<u32>,
}

/// `status`: level 0 info, 1 warning, 2 error.
#[derive(Debug, Serialize, Deserialize)]
pub struct Status {
    pub op: String,
    pub level: u8,
    pub message: String,
}

/// A client's subscription request.
#[derive(Debug, Deserialize)]
#[serde(rename_all = "camelCase")]
struct Subscription {
    id: u32,
    channel_id: u32,
}

/// The client messages this server understands.
#[derive(Debug, Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum ClientMessage {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    #[serde(rename_all = "camelCase")]
    Unsubscribe {
        subscription_ids: Vec<u32>,
    },
}

fn text<T: Serialize>(v: &T) -> Message {
    Message::Text(serde_json::to_string(v).unwrap_or_default().into())
}

fn status_message(level: Level, message: impl Into<String>) -> Message {
    let level = match level {
        Level::Info => 0,
        Level::Warning => 1,
        Level::Error => 2,
    };
    text(&Status { op: "status".into(), level, message: message.into() })
}

/// What a subscription is to: a run's channel, or the current set's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Target {
    Run(i64, Kind),
    Current(Kind),
}

impl Target {
    fn topic(self) -> String {
        match self {
            Target::Run(run, kind) => format!("/run/{run}/{}", kind.name()),
            Target::Current(kind) => format!("/current/{}", kind.name()),
        }
    }
}

/// The topic named for messages lost before the connection could tell whose they were.
const LAGGED: &str = "unknown (the connection fell behind)";
/// How often a connection that lost messages retries telling its client.
const REPORT_LOST: std::time::Duration = std::time::Duration::from_millis(200);

struct Sub {
    target: Target,
    /// The run whose messages it got last and the next sample time it takes (decimation).
    run: i64,
    next_t: f64,
}

/// Serves one Foxglove connection until the client leaves, the server shuts down or the
/// connection's token is revoked (then nothing more is sent: the socket closes with 1008).
pub async fn connection(
    socket: WebSocket,
    fox: Arc<FoxHub>,
    mut shutdown: watch::Receiver<bool>,
    rate_hz: f64,
    max_subscriptions: usize,
    revoked: Option<Revoked>,
) {
    fox.counters.connected();
    fox.clients.fetch_add(1, Ordering::Relaxed);
    let _open = Open(fox.clone());
    let (mut sink, mut stream) = socket.split();
    let (out, mut out_rx) = mpsc::channel::<Message>(CLIENT_QUEUE);
    // A close frame sent here skips whatever is still queued.
    let (close_now, mut close_rx) = tokio::sync::oneshot::channel::<CloseFrame>();
    let writer = tokio::spawn(async move {
        let mut may_close = true;
        loop {
            tokio::select! {
                biased;
                c = &mut close_rx, if may_close => match c {
                    Ok(frame) => {
                        let _ = sink.send(Message::Close(Some(frame))).await;
                        return;
                    }
                    Err(_) => may_close = false,
                },
                m = out_rx.recv() => {
                    let Some(m) = m else { break };
                    if sink.send(m).await.is_err() {
                        break;
                    }
                }
            }
        }
        let _ = sink.close().await;
    });
    let mut revoked = std::pin::pin!(async move {
        match revoked {
            Some(r) => r.await,
            None => std::future::pending().await,
        }
    });
    let mut close_now = Some(close_now);
    // Subscribe before the snapshot: a run that starts in between is advertised once.
    let mut events = fox.events.subscribe();
    let mut frames = fox.frames.subscribe();
    let info = ServerInfo {
        op: "serverInfo".into(),
        name: format!("hssv {}", env!("CARGO_PKG_VERSION")),
        capabilities: Vec::new(),
        supported_encodings: Vec::new(),
        metadata: HashMap::from([
            ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
            ("rate_hz".to_string(), rate_hz.to_string()),
            ("current".to_string(), "/current/* follows the newest running real-time run".to_string()),
        ]),
        session_id: SESSION.get_or_init(|| now_us().to_string()).clone(),
    };
    let mut c = Conn {
        fox: fox.clone(),
        out: out.clone(),
        advertised: HashMap::new(),
        subs: HashMap::new(),
        period: 1.0 / rate_hz,
        max_subscriptions,
        lost: BTreeMap::new(),
    };
    c.send(text(&info)).await;
    let mut first = fox.channels(None, CURRENT_BASE);
    let open: Vec<(i64, u32)> = fox.runs().iter().map(|(id, ch)| (*id, ch.base)).collect();
    for (id, base) in open {
        c.advertised.insert(id, base);
        first.extend(fox.channels(Some(id), base));
    }
    c.send(text(&Advertise { op: "advertise".into(), channels: first })).await;
    let mut report = tokio::time::interval(REPORT_LOST);
    report.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut closing = *shutdown.borrow_and_update();
    while !closing {
        tokio::select! {
            biased;
            () = &mut revoked => {
                let reason = "the API token was revoked".into();
                if let Some(tx) = close_now.take() {
                    let _ = tx.send(CloseFrame { code: axum::extract::ws::close_code::POLICY, reason });
                }
                break;
            }
            msg = stream.next() => match msg {
                Some(Ok(Message::Text(t))) => c.handle(t.as_str()).await,
                Some(Ok(Message::Binary(_))) => {
                    c.send(status_message(Level::Warning, "this server does not take client publishing (no clientPublish capability)")).await;
                }
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                Some(Ok(_)) => {}
            },
            e = events.recv() => match e {
                Ok(e) => {
                    // What was published before the event goes first: a run's last
                    // messages before its channels are withdrawn.
                    c.drain(&mut frames);
                    c.event(e).await;
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    c.send(status_message(Level::Warning, format!("missed {n} channel updates; reconnect to resynchronise"))).await;
                }
                Err(broadcast::error::RecvError::Closed) => break,
            },
            f = frames.recv() => match f {
                Ok(f) => c.frame(&f),
                Err(broadcast::error::RecvError::Lagged(n)) => c.lost(LAGGED, None, n),
                Err(broadcast::error::RecvError::Closed) => break,
            },
            _ = report.tick(), if !c.lost.is_empty() => c.report_lost(),
            _ = shutdown.changed() => closing = true,
        }
    }
    drop(c);
    drop(out);
    let abort = writer.abort_handle();
    if tokio::time::timeout(CLOSE_GRACE, writer).await.is_err() {
        abort.abort();
    }
}

/// The session id of this server process (a client resets its state when it changes).
static SESSION: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Counts a connection out however it ends.
struct Open(Arc<FoxHub>);

impl Drop for Open {
    fn drop(&mut self) {
        self.0.clients.fetch_sub(1, Ordering::Relaxed);
        self.0.counters.disconnected();
    }
}

struct Conn {
    fox: Arc<FoxHub>,
    out: mpsc::Sender<Message>,
    /// Runs advertised to this client, with their channel base.
    advertised: HashMap<i64, u32>,
    subs: HashMap<u32, Sub>,
    /// Seconds of run time between two samples sent on one subscription.
    period: f64,
    max_subscriptions: usize,
    /// Messages dropped since the last warning, by topic.
    lost: BTreeMap<String, u64>,
}

impl Conn {
    /// Sends a protocol message (waits for room: these are few and must not be lost).
    async fn send(&self, m: Message) {
        let _ = self.out.send(m).await;
    }

    fn target(&self, channel: u32) -> Option<Target> {
        if (CURRENT_BASE..CURRENT_BASE + 3).contains(&channel) {
            return Some(Target::Current(KINDS[(channel - CURRENT_BASE) as usize]));
        }
        self.advertised
            .iter()
            .find(|(_, base)| (**base..**base + 3).contains(&channel))
            .map(|(run, base)| Target::Run(*run, KINDS[(channel - base) as usize]))
    }

    async fn handle(&mut self, text: &str) {
        let msg: ClientMessage = match serde_json::from_str(text) {
            Ok(m) => m,
            Err(e) => {
                let m = format!("not understood ({e}); this server takes subscribe and unsubscribe");
                self.send(status_message(Level::Warning, m)).await;
                return;
            }
        };
        match msg {
            ClientMessage::Subscribe { subscriptions } => {
                for s in subscriptions {
                    let Some(target) = self.target(s.channel_id) else {
                        let m = format!("subscription {}: channel {} is not advertised", s.id, s.channel_id);
                        self.send(status_message(Level::Warning, m)).await;
                        continue;
                    };
                    if !self.subs.contains_key(&s.id) && self.subs.len() >= self.max_subscriptions {
                        let m = format!(
                            "subscription {}: at most {} subscriptions per connection (limits.ws_subscriptions)",
                            s.id, self.max_subscriptions
                        );
                        self.send(status_message(Level::Error, m)).await;
                        continue;
                    }
                    self.subs.insert(s.id, Sub { target, run: -1, next_t: f64::NEG_INFINITY });
                }
            }
            ClientMessage::Unsubscribe { subscription_ids } => {
                for id in subscription_ids {
                    self.subs.remove(&id);
                }
            }
        }
    }

    async fn event(&mut self, e: Event) {
        match e {
            Event::Advertise(run) => {
                if self.advertised.contains_key(&run) {
                    return;
                }
                let Some(base) = self.fox.runs().get(&run).map(|c| c.base) else { return };
                self.advertised.insert(run, base);
                let channels = self.fox.channels(Some(run), base);
                self.send(text(&Advertise { op: "advertise".into(), channels })).await;
            }
            Event::Unadvertise(run) => {
                let Some(base) = self.advertised.remove(&run) else { return };
                self.subs.retain(|_, s| !matches!(s.target, Target::Run(r, _) if r == run));
                let channel_ids = (base..base + 3).collect();
                self.send(text(&Unadvertise { op: "unadvertise".into(), channel_ids })).await;
            }
            Event::Status(level, message) => self.send(status_message(level, message)).await,
            Event::Ended(run, [samples, predictions, events]) => {
                // What was lost of the run is told before its end (waiting for room: the
                // client must be able to add up what it got, lost and what was published).
                if let Some(m) = self.take_lost_report() {
                    self.send(status_message(Level::Warning, m)).await;
                }
                let m = format!(
                    "run {run} telemetry ended: {samples} samples, {predictions} predictions, {events} events published"
                );
                self.send(status_message(Level::Info, m)).await;
            }
        }
    }

    /// Sends `f` on every subscription that wants it, decimated; drops what does not fit.
    fn frame(&mut self, f: &Frame) {
        let mut dropped = Vec::new();
        for (id, s) in self.subs.iter_mut() {
            let wants = match s.target {
                Target::Run(run, kind) => run == f.run && kind == f.kind,
                Target::Current(kind) => f.current && kind == f.kind,
            };
            if !wants {
                continue;
            }
            if s.run != f.run {
                s.run = f.run;
                s.next_t = f64::NEG_INFINITY;
            }
            if f.kind != Kind::Events {
                if f.t + 1e-9 < s.next_t {
                    continue;
                }
                s.next_t = f.t + self.period;
            }
            let mut b = Vec::with_capacity(13 + f.payload.len());
            b.push(MESSAGE_DATA);
            b.extend_from_slice(&id.to_le_bytes());
            b.extend_from_slice(&f.log_ns.to_le_bytes());
            b.extend_from_slice(&f.payload);
            if let Err(mpsc::error::TrySendError::Full(_)) = self.out.try_send(Message::Binary(b.into())) {
                dropped.push(s.target);
            }
        }
        for target in dropped {
            self.lost(&target.topic(), Some(f.kind), 1);
        }
    }

    /// Takes every frame already published (before an event that may withdraw their channels).
    fn drain(&mut self, frames: &mut broadcast::Receiver<Arc<Frame>>) {
        loop {
            match frames.try_recv() {
                Ok(f) => self.frame(&f),
                Err(broadcast::error::TryRecvError::Lagged(n)) => self.lost(LAGGED, None, n),
                Err(_) => return,
            }
        }
    }

    /// Counts `n` messages of `topic` this client lost (of channel `kind`, if known), and
    /// tells it once its queue has room again.
    fn lost(&mut self, topic: &str, kind: Option<Kind>, n: u64) {
        self.fox.counters.foxglove_dropped(kind.map_or(KINDS.len(), |k| k as usize), n);
        match self.lost.get_mut(topic) {
            Some(c) => *c += n,
            None => {
                self.lost.insert(topic.to_string(), n);
            }
        }
        self.report_lost();
    }

    /// The warning status message of what was lost since the last one, if the queue has room.
    fn report_lost(&mut self) {
        if self.lost.is_empty() || self.out.capacity() <= self.out.max_capacity() / 2 {
            return;
        }
        let out = self.out.clone();
        let Ok(permit) = out.try_reserve() else { return };
        if let Some(m) = self.take_lost_report() {
            permit.send(status_message(Level::Warning, m));
        }
    }

    /// The text of what was lost since the last report (then forgotten), if anything was.
    fn take_lost_report(&mut self) -> Option<String> {
        if self.lost.is_empty() {
            return None;
        }
        let total: u64 = self.lost.values().sum();
        let each: Vec<String> = self.lost.iter().map(|(t, n)| format!("{t}: {n}")).collect();
        self.lost.clear();
        Some(format!("this connection is too slow: {total} messages dropped ({})", each.join(", ")))
    }
}

/// The messages of one run, encoded once for every Foxglove connection, with the recording's
/// log times (run start + t). Lives in the run's forwarder task, never on the loop's thread.
pub struct RunPublisher {
    fox: Arc<FoxHub>,
    run: i64,
    prediction: Vec<sim::engine::Sample>,
    samples: usize,
    /// The run's start on the wall clock (t = 0), ns since the Unix epoch: the recording's.
    start_ns: Option<u64>,
    /// Messages published of each kind (in [`KINDS`] order).
    published: [u64; 3],
}

impl RunPublisher {
    pub fn new(fox: Arc<FoxHub>, run: i64) -> Self {
        Self { fox, run, prediction: Vec::new(), samples: 0, start_ns: None, published: [0; 3] }
    }

    /// The run's start on the wall clock, ns since the Unix epoch, as its recording has it
    /// (`Telemetry::start`). A run that never tells (an older caller) is placed by its first
    /// message: now, less that message's time from the start.
    pub fn set_start_ns(&mut self, ns: u64) {
        self.start_ns = Some(ns);
    }

    /// The log time of `t` s from the start: what the recorder writes for the same `t`.
    fn log_ns(&mut self, t: f64) -> u64 {
        let start = *self.start_ns.get_or_insert_with(|| {
            (u64::try_from(now_us()).unwrap_or(0) * 1000).saturating_sub(record::log_time_ns(t))
        });
        start.saturating_add(record::log_time_ns(t))
    }

    pub fn set_prediction(&mut self, p: Vec<sim::engine::Sample>) {
        self.prediction = p;
    }

    /// A sample of the run, with the prediction's sample of the same index.
    pub fn sample(&mut self, s: &sim::engine::Sample) {
        let i = self.samples;
        self.samples += 1;
        if !self.fox.active() {
            return;
        }
        let log_ns = self.log_ns(s.t);
        let mut b = Vec::with_capacity(128);
        record::sample_cdr(&mut b, s);
        self.publish(Frame {
            run: self.run,
            kind: Kind::Sample,
            t: s.t,
            log_ns,
            payload: b.into(),
            current: false,
        });
        if let Some(p) = self.prediction.get(i).copied() {
            let log_ns = self.log_ns(p.t);
            let mut b = Vec::with_capacity(48);
            record::prediction_cdr(&mut b, &p);
            self.publish(Frame {
                run: self.run,
                kind: Kind::Prediction,
                t: p.t,
                log_ns,
                payload: b.into(),
                current: false,
            });
        }
    }

    /// A loop event or trip, as a `foxglove.Log` message.
    pub fn log(&mut self, t: f64, level: Level, message: &str) {
        if !self.fox.active() {
            return;
        }
        let log_ns = self.log_ns(t);
        let mut b = Vec::with_capacity(64 + message.len());
        record::log_json(&mut b, log_ns, level, message);
        self.publish(Frame {
            run: self.run,
            kind: Kind::Events,
            t,
            log_ns,
            payload: b.into(),
            current: false,
        });
    }

    /// Publishes one message and counts it.
    fn publish(&mut self, frame: Frame) {
        self.published[frame.kind as usize] += 1;
        self.fox.publish(frame);
    }

    /// The run's telemetry ended: every connection is told what was published of it.
    pub fn finish(&self) {
        if self.fox.active() {
            self.fox.telemetry_ended(self.run, self.published);
        }
    }

    /// The name under which `Kind` messages appear (for logs and tests).
    pub fn topic(run: i64, kind: Kind) -> String {
        format!("/run/{run}/{}", kind.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(run: i64, t: f64) -> Frame {
        Frame {
            run,
            kind: Kind::Sample,
            t,
            log_ns: 1_700_000_000_000_000_000,
            payload: Bytes::from_static(b"{}"),
            current: false,
        }
    }

    /// A 50 Hz connection subscribed to `/current/sample` (id 0) and run `run`'s sample (id 1).
    fn watching(fox: &Arc<FoxHub>, out: mpsc::Sender<Message>, run: i64, base: u32) -> Conn {
        let mut c = Conn {
            fox: fox.clone(),
            out,
            advertised: HashMap::from([(run, base)]),
            subs: HashMap::new(),
            period: 1.0 / 50.0,
            max_subscriptions: 8,
            lost: BTreeMap::new(),
        };
        let sub = |target| Sub { target, run: -1, next_t: f64::NEG_INFINITY };
        c.subs.insert(0, sub(Target::Current(Kind::Sample)));
        c.subs.insert(1, sub(Target::Run(run, Kind::Sample)));
        c
    }

    /// A client whose socket queue is full loses messages without the publisher waiting;
    /// samples are decimated to the connection's rate in run time.
    #[test]
    fn a_full_client_queue_drops_messages_and_samples_are_decimated() {
        let fox = Arc::new(FoxHub::default());
        fox.run_started(5, true);
        let (out, mut rx) = mpsc::channel(4);
        let mut c = watching(&fox, out, 5, FIRST_RUN_BASE);
        let before = fox.counters.read().foxglove_dropped_frames[0];
        // 1 s of a 1 kHz run: 50 samples per subscription pass the decimation, 4 fit the queue.
        for k in 0..1000 {
            c.frame(&Frame { current: true, ..frame(5, k as f64 * 1e-3) });
        }
        c.frame(&frame(6, 0.0)); // another run's message reaches neither subscription
        let mut got = Vec::new();
        while let Ok(m) = rx.try_recv() {
            got.push(m);
        }
        assert_eq!(got.len(), 4);
        let Message::Binary(b) = &got[0] else { panic!("{:?}", got[0]) };
        assert_eq!(b[0], MESSAGE_DATA);
        assert_eq!(u64::from_le_bytes(b[5..13].try_into().unwrap()), 1_700_000_000_000_000_000);
        assert_eq!(&b[13..], b"{}");
        let lost: u64 = c.lost.values().sum();
        assert_eq!(lost, 2 * 50 - 4, "every decimated message that did not fit is counted");
        assert_eq!(c.lost.keys().collect::<Vec<_>>(), ["/current/sample", "/run/5/sample"], "by topic");
        assert_eq!(fox.counters.read().foxglove_dropped_frames[0] - before, lost, "each one counted");
        // Once the client has read its queue, it is told what it lost, topic by topic.
        drop(got);
        c.report_lost();
        let Ok(Message::Text(t)) = rx.try_recv() else { panic!("a status message") };
        assert!(t.contains("96 messages dropped") && t.contains("/run/5/sample: "), "{t}");
        assert!(c.lost.is_empty());
    }

    /// A run that outpaces the wall clock: its messages published while it was current reach
    /// `/current/` and its own channel even when the connection gets to them after the run
    /// ended and its channels were withdrawn.
    #[tokio::test]
    async fn a_runs_last_messages_arrive_before_its_channels_are_withdrawn() {
        let fox = Arc::new(FoxHub::default());
        let mut frames = fox.frames.subscribe();
        let mut events = fox.events.subscribe();
        fox.run_started(7, false);
        let base = fox.runs().get(&7).unwrap().base;
        let (out, mut rx) = mpsc::channel(64);
        let mut c = watching(&fox, out, 7, base);
        for k in 0..10 {
            fox.publish(frame(7, k as f64 * 0.02));
        }
        fox.run_ended(7);
        // The connection only now gets to the events: the advertisement, then the withdrawal.
        while let Ok(e) = events.try_recv() {
            c.drain(&mut frames);
            c.event(e).await;
        }
        let mut data = 0;
        while let Ok(m) = rx.try_recv() {
            data += usize::from(matches!(m, Message::Binary(_)));
        }
        assert_eq!(data, 20, "10 messages on each of the two subscriptions");
        assert!(c.lost.is_empty());
    }

    /// A run's end reaches a slow connection after the run's last messages and the report of
    /// what it lost, with what was published: received plus told lost is what was published.
    #[tokio::test]
    async fn a_runs_end_follows_its_messages_and_the_loss_report_with_the_published_counts() {
        let fox = Arc::new(FoxHub::default());
        let mut frames = fox.frames.subscribe();
        let mut events = fox.events.subscribe();
        fox.clients.fetch_add(1, Ordering::Relaxed);
        fox.run_started(9, false);
        let base = fox.runs().get(&9).unwrap().base;
        let (out, mut rx) = mpsc::channel(4);
        let mut c = watching(&fox, out, 9, base);
        let mut p = RunPublisher::new(fox.clone(), 9);
        for k in 0..100 {
            p.sample(&sim::engine::Sample { t: f64::from(k) * 0.02, ..Default::default() });
        }
        p.log(1.0, Level::Info, "pitch step");
        p.finish();
        fox.run_ended(9);
        // The client reads only once the connection waits on it.
        let reader = tokio::spawn(async move {
            let (mut data, mut texts) = (0u64, Vec::new());
            while let Some(m) = rx.recv().await {
                match m {
                    Message::Binary(_) => data += 1,
                    Message::Text(t) => texts.push(t.to_string()),
                    _ => {}
                }
            }
            (data, texts)
        });
        while let Ok(e) = events.try_recv() {
            c.drain(&mut frames);
            c.event(e).await;
        }
        drop(c);
        let (data, texts) = reader.await.unwrap();
        let end = texts.iter().position(|t| t.contains("run 9 telemetry ended")).expect("the end is told");
        assert!(texts[end].contains("100 samples, 0 predictions, 1 events published"), "{}", texts[end]);
        let report = texts.iter().position(|t| t.contains("messages dropped")).expect("the loss is told");
        assert!(report < end, "{texts:?}");
        let lost: u64 = texts[report]
            .split_once("too slow: ")
            .and_then(|(_, r)| r.split_once(' '))
            .and_then(|(n, _)| n.parse().ok())
            .unwrap();
        assert!(lost > 0, "{texts:?}");
        // Two sample subscriptions (/current/ and the run's own) of 100 samples each.
        assert_eq!(data + lost, 200, "received {data} + told lost {lost}: {texts:?}");
    }

    #[test]
    fn the_current_run_prefers_the_newest_real_time_run() {
        let fox = FoxHub::default();
        assert_eq!(fox.current(), None);
        fox.run_started(1, false);
        assert_eq!(fox.current(), Some(1));
        fox.run_started(2, true);
        fox.run_started(3, false);
        assert_eq!(fox.current(), Some(2), "the real-time run stays current");
        fox.run_ended(2);
        assert_eq!(fox.current(), Some(3));
        fox.run_ended(3);
        fox.run_ended(1);
        assert_eq!(fox.current(), None);
    }

    /// The shipped layouts plot only fields the channels have: the live one the `/current/`
    /// set, the recording one the MCAP's topics.
    #[test]
    fn the_shipped_layouts_plot_fields_of_the_channels() {
        for (text, prefix) in [
            (include_str!("../../../docs/foxglove-layout.json"), "/current"),
            (include_str!("../../../docs/foxglove-layout-recording.json"), ""),
        ] {
            let v: serde_json::Value = serde_json::from_str(text).unwrap();
            let panels = v["configById"].as_object().unwrap();
            let mut plotted = 0;
            for (id, cfg) in panels {
                if let Some(t) = cfg.get("topicToRender") {
                    assert_eq!(t, &format!("{prefix}{}", record::EVENTS_TOPIC), "{id}");
                }
                for path in cfg["paths"].as_array().into_iter().flatten() {
                    let value = path["value"].as_str().unwrap();
                    let (topic, field) = value.split_once('.').unwrap();
                    let def = [record::SAMPLE, record::PREDICTION]
                        .into_iter()
                        .find(|d| format!("{prefix}{}", d.topic) == topic)
                        .unwrap_or_else(|| panic!("{value}: no such channel"));
                    assert!(def.fields.iter().any(|f| f.name == field), "{value}: no such field");
                    plotted += 1;
                }
            }
            assert!(plotted >= 10, "Figs. 13–15 plotted: {plotted} series");
        }
    }

    #[test]
    fn channels_carry_the_recorders_schemas() {
        let fox = FoxHub::default();
        let ch = fox.channels(Some(7), 40);
        assert_eq!(
            ch.iter().map(|c| c.topic.as_str()).collect::<Vec<_>>(),
            ["/run/7/sample", "/run/7/prediction", "/run/7/events"]
        );
        assert_eq!(ch[0].schema, record::ros2msg(&record::SAMPLE));
        assert_eq!((ch[0].encoding.as_str(), ch[0].schema_encoding.as_str()), ("cdr", "ros2msg"));
        assert_eq!(ch[1].schema_name, record::PREDICTION.schema);
        assert_eq!(ch[2].schema_name, "foxglove.Log");
        assert_eq!((ch[2].encoding.as_str(), ch[2].schema_encoding.as_str()), ("json", "jsonschema"));
        assert_eq!(ch.iter().map(|c| c.id).collect::<Vec<_>>(), [40, 41, 42]);
        assert_eq!(RunPublisher::topic(7, Kind::Events), ch[2].topic);
    }
}
