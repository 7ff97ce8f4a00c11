//! The live hub (design decision 3 (ARCHITECTURE.md)): run status events for everyone, and each run's
//! telemetry for whoever watches it, over the WebSocket `/api/v1/live`.
//!
//! The path of a sample: the loop's [`LiveSink`] `try_send`s it into a bounded channel (a
//! full channel drops it: the loop never waits); the run's forwarder task turns it into one
//! JSON frame (paced to wall-clock for real-time runs) and broadcasts it; each subscription
//! decimates to its client's rate and `try_send`s into that connection's own bounded
//! queue, which one writer task drains into the socket. A slow client fills only its own
//! queue and loses frames; the loop and the other clients never notice.
//!
//! Client → server, text frames of JSON:
//! `{"op":"subscribe","channel":"status"}`,
//! `{"op":"subscribe","channel":"telemetry","run":ID,"rate_hz":50}`, and the same with
//! `"op":"unsubscribe"`. The same subscriptions can be made on connect with the query
//! `?status=true&run=ID&rate_hz=R`. Server → client: `subscribed`, `unsubscribed`,
//! `status`, `telemetry`, `event` (a loop marker), `end` (a run's telemetry ended),
//! `lagged` (frames were dropped for this client) and `error` messages, each with `type`.
//!
//! History on join: the forwarder also keeps each live run's frames so far ([`History`]:
//! samples at the hub's default rate, thinned to half the rate whenever they would pass
//! `limits.live_history_samples`, so the whole run fits in bounded memory; its events; its
//! latest loop timing). A telemetry subscription to a running run first gets them as
//! `history` messages (`{"type":"history","run":ID,"frames":[…],"done":bool}`, the frames
//! as live, oldest first, decimated to the subscription's rate), then the live frames that
//! follow, with neither a gap nor a repeat between the two. A subscription by message with
//! `"coarse_first": true` gets the history's samples at a coarse spacing first (at most
//! [`COARSE_SAMPLES`], so a slow link draws the whole run at once) and then the ones between
//! them (`"refine": true` on those messages: they go between the samples already sent).
//!
//! A client that falls behind (its socket queue full) keeps the newest live samples: the
//! oldest waiting ones are dropped, never events or the end; and its live rate halves (down
//! to an eighth of the one asked) until its queue has drained, told by `rate` messages
//! (`{"type":"rate","run":ID,"rate_hz":R,"asked_hz":A}`). A client that sees itself fall
//! behind (the kernel's buffers hide a slow link from the server) may ask for a lower rate
//! without its history again: `{"op":"rate","channel":"telemetry","run":ID,"rate_hz":R}`.

use crate::counters::Counters;
use crate::foxglove::{FoxHub, RunPublisher};
use crate::revoked::Revoked;
use crate::time::{now_us, rfc3339};
use api::RunStatus;
use axum::extract::ws::{Message, Utf8Bytes, WebSocket};
use futures_util::{SinkExt, StreamExt};
use serde::{Deserialize, Serialize};
use serde_json::json;
use sim::engine::{Level, Sample, StopFlag, Telemetry};
use sim::pacer::LoopTiming;
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use tokio::sync::{broadcast, mpsc, watch};

/// Frames a run's broadcast keeps for subscribers that fall behind.
const RUN_BROADCAST: usize = 1024;
/// Status events kept for subscribers that fall behind.
const STATUS_BROADCAST: usize = 8192;
/// Messages queued for one client's socket before its telemetry frames are dropped.
const CLIENT_QUEUE: usize = 256;
/// How long a closing connection may take to flush its queue.
const CLOSE_GRACE: std::time::Duration = std::time::Duration::from_secs(2);
/// Capacity of the loop → forwarder channel of a run that is not paced.
const FAST_RUN_CHANNEL: usize = 4096;

/// What a frame is: a sample (decimated per subscriber), an event or abort (always sent),
/// the loop's timing (only the latest is kept) or the end of the stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameKind {
    Sample,
    Event,
    Timing,
    End,
}

impl FrameKind {
    /// The kind of a frame by its `type` (an agent streams frames as JSON).
    pub fn of_type(ty: &str) -> Self {
        match ty {
            "telemetry" => Self::Sample,
            "loop_timing" => Self::Timing,
            "end" => Self::End,
            _ => Self::Event,
        }
    }
}

/// One telemetry or loop-event frame of a run, serialised once for every subscriber.
#[derive(Debug)]
pub struct Frame {
    /// Run time, s.
    pub t: f64,
    pub kind: FrameKind,
    pub text: Utf8Bytes,
}

/// Notes of a run waiting for its recorder (it takes them with every sample it records).
const NOTES_WAITING: usize = 64;

/// Events a run's history keeps (later ones reach live viewers only).
const HISTORY_EVENTS: usize = 4096;
/// Frames per `history` message.
const HISTORY_CHUNK: usize = 500;
/// Samples of a coarse-first history's first part.
const COARSE_SAMPLES: usize = 200;

/// A live run's frames so far, for a client that joins late (see the module's doc).
pub struct History {
    samples: Vec<Arc<Frame>>,
    events: Vec<Arc<Frame>>,
    timing: Option<Arc<Frame>>,
    /// Spacing of the kept samples, s: doubles at each thinning.
    period: f64,
    next_t: f64,
    max_samples: usize,
    /// Run time of the newest frame.
    last_t: Option<f64>,
}

impl History {
    fn new(rate_hz: f64, max_samples: usize) -> Self {
        Self {
            samples: Vec::new(),
            events: Vec::new(),
            timing: None,
            period: 1.0 / rate_hz,
            next_t: f64::NEG_INFINITY,
            max_samples: max_samples.max(2),
            last_t: None,
        }
    }

    /// Whether a sample at run time `t` would be kept (the forwarder serialises it only then,
    /// or when someone watches).
    fn wants(&self, t: f64) -> bool {
        t + 1e-9 >= self.next_t
    }

    fn push(&mut self, f: &Arc<Frame>) {
        if f.t.is_finite() {
            self.last_t = Some(self.last_t.map_or(f.t, |l| l.max(f.t)));
        }
        match f.kind {
            FrameKind::Sample if self.wants(f.t) => {
                self.samples.push(f.clone());
                self.next_t = f.t + self.period;
                if self.samples.len() >= self.max_samples {
                    // Every other sample goes: the whole run stays, at half the rate.
                    let mut keep = false;
                    self.samples.retain(|_| {
                        keep = !keep;
                        keep
                    });
                    self.period *= 2.0;
                    self.next_t = self.samples.last().map_or(f64::NEG_INFINITY, |l| l.t + self.period);
                }
            }
            FrameKind::Sample | FrameKind::End => {}
            FrameKind::Event if self.events.len() < HISTORY_EVENTS => self.events.push(f.clone()),
            FrameKind::Event => {}
            FrameKind::Timing => self.timing = Some(f.clone()),
        }
    }

    /// Every kept frame, oldest first (samples and events merged by run time; the latest
    /// loop timing last).
    fn frames(&self) -> Vec<Arc<Frame>> {
        let mut out = Vec::with_capacity(self.samples.len() + self.events.len() + 1);
        let (mut a, mut b) = (self.samples.iter().peekable(), self.events.iter().peekable());
        loop {
            let next = match (a.peek(), b.peek()) {
                (Some(x), Some(y)) => {
                    if y.t <= x.t || !y.t.is_finite() {
                        b.next()
                    } else {
                        a.next()
                    }
                }
                (Some(_), None) => a.next(),
                (None, Some(_)) => b.next(),
                (None, None) => break,
            };
            out.extend(next.cloned());
        }
        out.extend(self.timing.clone());
        out
    }
}

struct RunChannel {
    tx: broadcast::Sender<Arc<Frame>>,
    /// Live subscriptions: the loop skips publishing when nobody watches a fast run.
    watchers: Arc<AtomicUsize>,
    /// The run's frames so far; its lock also orders a subscription against the frames
    /// sent (a joiner gets each frame once: in the history or live).
    history: Arc<Mutex<History>>,
}

/// Sends `frame` to a run's subscribers and keeps it in its history, as one step.
fn publish(tx: &broadcast::Sender<Arc<Frame>>, history: &Mutex<History>, frame: Frame) {
    let frame = Arc::new(frame);
    let mut h = history.lock().unwrap_or_else(PoisonError::into_inner);
    h.push(&frame);
    if tx.receiver_count() > 0 {
        let _ = tx.send(frame);
    }
}

/// The hub: status broadcast, per-run telemetry broadcasts, and the shutdown signal.
pub struct Hub {
    status: broadcast::Sender<Utf8Bytes>,
    runs: Mutex<HashMap<i64, RunChannel>>,
    /// The note inboxes of the runs this server flies, for their recordings' `/notes`.
    notes: Mutex<HashMap<i64, record::NoteSender>>,
    shutdown: watch::Sender<bool>,
    /// The same runs for Foxglove clients (`/api/v1/foxglove`).
    pub fox: Arc<FoxHub>,
    /// Connections and dropped frames, live and Foxglove alike, for `/metrics`.
    pub counters: Arc<Counters>,
    /// Rate a subscription gets when it asks for none, Hz.
    pub default_rate_hz: f64,
    /// Highest rate a subscription may ask for, Hz.
    pub max_rate_hz: f64,
    /// Most samples a run's history keeps before it thins them (`limits.live_history_samples`).
    pub history_samples: usize,
}

/// A run's status change, as broadcast to every status subscriber.
#[derive(Clone, Debug, Serialize)]
pub struct StatusEvent {
    pub run: i64,
    pub campaign: Option<i64>,
    pub status: &'static str,
    pub verdict: Option<String>,
    pub at_ms: i64,
}

/// A subscription to one run's frames; counts as a watcher until dropped.
pub struct RunSubscription {
    pub rx: broadcast::Receiver<Arc<Frame>>,
    /// The run's frames before the first one `rx` gets, oldest first.
    pub history: Vec<Arc<Frame>>,
    watchers: Arc<AtomicUsize>,
}

impl Drop for RunSubscription {
    fn drop(&mut self) {
        self.watchers.fetch_sub(1, Ordering::Relaxed);
    }
}

impl Hub {
    /// A hub with the given default and highest telemetry rates, and the most samples a
    /// run's history keeps before thinning them.
    pub fn new(default_rate_hz: f64, max_rate_hz: f64, history_samples: usize) -> Self {
        let counters = Arc::new(Counters::default());
        Self {
            history_samples,
            status: broadcast::channel(STATUS_BROADCAST).0,
            runs: Mutex::new(HashMap::new()),
            notes: Mutex::new(HashMap::new()),
            shutdown: watch::channel(false).0,
            fox: Arc::new(FoxHub::new(counters.clone())),
            counters,
            default_rate_hz,
            max_rate_hz,
        }
    }

    fn runs(&self) -> std::sync::MutexGuard<'_, HashMap<i64, RunChannel>> {
        self.runs.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn channel(&self, run: i64) -> (broadcast::Sender<Arc<Frame>>, Arc<AtomicUsize>, Arc<Mutex<History>>) {
        let mut runs = self.runs();
        let c = runs.entry(run).or_insert_with(|| RunChannel {
            tx: broadcast::channel(RUN_BROADCAST).0,
            watchers: Arc::new(AtomicUsize::new(0)),
            history: Arc::new(Mutex::new(History::new(self.default_rate_hz, self.history_samples))),
        });
        (c.tx.clone(), c.watchers.clone(), c.history.clone())
    }

    /// Run time of the newest frame of a live run, s (`None` before its first, or when it
    /// is not live).
    pub fn last_t(&self, run: i64) -> Option<f64> {
        let history = self.runs().get(&run).map(|c| c.history.clone())?;
        let h = history.lock().unwrap_or_else(PoisonError::into_inner);
        h.last_t
    }

    /// Tells a live run's viewers (and its history) that someone asked to cancel it:
    /// an `event` frame with `kind` `cancel`, `by` and `reason`.
    pub fn cancel_note(&self, run: i64, t: Option<f64>, message: &str, by: &str, reason: Option<&str>) {
        let (tx, _, history) = self.channel(run);
        let t = t.unwrap_or(0.0);
        let text = json!({
            "type": "event", "run": run, "t": t, "message": message,
            "kind": "cancel", "by": by, "reason": reason,
        })
        .to_string();
        publish(&tx, &history, Frame { t, kind: FrameKind::Event, text: text.into() });
    }

    /// Tells a live run's viewers (and its history) that the crew wrote a note while it ran:
    /// an `event` frame with `kind` `note`, `by`, `text` and the note's `id` and `at`; and
    /// hands it to the run's recording when this server flies it (`false`: it could not, the
    /// run is flown elsewhere, has ended, or has [`NOTES_WAITING`] notes not yet recorded).
    pub fn session_note(&self, run: i64, note: &api::Note, at_unix_ms: i64) -> bool {
        let recorded =
            self.notes.lock().unwrap_or_else(PoisonError::into_inner).get(&run).is_some_and(|tx| {
                tx.send(record::Note { at_unix_ms, author: note.author.clone(), text: note.text.clone() })
            });
        let t = self.last_t(run).unwrap_or(0.0);
        let (tx, _, history) = self.channel(run);
        let text = json!({
            "type": "event", "run": run, "t": t, "message": format!("note by {}: {}", note.author, note.text),
            "kind": "note", "by": note.author, "text": note.text, "id": note.id, "at": note.at,
        })
        .to_string();
        publish(&tx, &history, Frame { t, kind: FrameKind::Event, text: text.into() });
        recorded
    }

    /// Broadcasts a status change to every status subscriber.
    pub fn publish_status(&self, e: &StatusEvent) {
        let text = json!({
            "type": "status",
            "run": e.run,
            "campaign": e.campaign,
            "status": e.status,
            "verdict": e.verdict,
            "at": rfc3339(e.at_ms),
        })
        .to_string();
        let _ = self.status.send(text.into());
        self.fox.publish_status(e.run, e.status, e.verdict.as_deref());
    }

    /// Subscribes to one run's telemetry (before or while it runs), with its history so far.
    pub fn subscribe_run(&self, run: i64) -> RunSubscription {
        let (tx, watchers, history) = self.channel(run);
        watchers.fetch_add(1, Ordering::Relaxed);
        let h = history.lock().unwrap_or_else(PoisonError::into_inner);
        RunSubscription { rx: tx.subscribe(), history: h.frames(), watchers }
    }

    /// Subscribes to every status change.
    pub fn subscribe_status(&self) -> broadcast::Receiver<Utf8Bytes> {
        self.status.subscribe()
    }

    /// The inbox of the notes written while run `run` flies here, for its recording (one per
    /// run; the notes it holds at most).
    pub fn note_inbox(&self, run: i64) -> record::NoteInbox {
        let (tx, inbox) = record::note_inbox(NOTES_WAITING);
        self.notes.lock().unwrap_or_else(PoisonError::into_inner).insert(run, tx);
        inbox
    }

    /// Forgets a run's channel: its subscribers see the end of the stream.
    pub fn close_run(&self, run: i64) {
        self.notes.lock().unwrap_or_else(PoisonError::into_inner).remove(&run);
        self.runs().remove(&run);
        self.fox.run_ended(run);
    }

    /// The shutdown signal, for other WebSocket protocols served beside this one.
    pub fn shutdown_signal(&self) -> watch::Receiver<bool> {
        self.shutdown.subscribe()
    }

    /// Relays one frame a remote agent streamed (already JSON) to the run's viewers and history.
    pub fn relay(&self, run: i64, t: f64, kind: FrameKind, text: String) {
        let (tx, _, history) = self.channel(run);
        publish(&tx, &history, Frame { t, kind, text: text.into() });
    }

    /// One sample as the telemetry frame viewers get (an agent streams these up).
    pub fn sample_frame(run: i64, s: &Sample, loop_us: i64) -> String {
        telemetry_frame(run, s, loop_us, None).text.to_string()
    }

    /// Tells every connection to close (server shutdown).
    pub fn shut_down(&self) {
        let _ = self.shutdown.send(true);
    }

    /// Starts the forwarder of a run and returns the sink its loop publishes to. With
    /// `realtime`, frames leave at wall-clock pace (sample time after the first sample),
    /// and the returned task ends when the last one has left (or `stop` is raised).
    /// `loop_watch` gives the limits the loop's timing is sent with, and whether their
    /// crossings are the run's events (a rig run).
    pub fn start_run(
        self: &Arc<Self>,
        run: i64,
        realtime: bool,
        expected_samples: usize,
        stop: StopFlag,
        loop_watch: LoopWatch,
    ) -> (LiveSink, tokio::task::JoinHandle<()>) {
        let capacity = if realtime { expected_samples.saturating_add(1024) } else { FAST_RUN_CHANNEL };
        let (tx, rx) = mpsc::channel(capacity.max(16));
        let (btx, watchers, history) = self.channel(run);
        let status = self.status.clone();
        self.fox.run_started(run, realtime);
        let fox = self.fox.clone();
        let fox_clients = fox.clients();
        let sink = LiveSink {
            tx,
            watchers,
            fox_clients,
            fox,
            counters: self.counters.clone(),
            realtime,
            dropped: 0,
            events: Vec::new(),
            run,
            status,
            loop_watch,
            loop_levels: [api::LoopLevel::Ok; 6],
        };
        let publisher = RunPublisher::new(self.fox.clone(), run);
        let task = tokio::spawn(forward(run, rx, btx, history, publisher, realtime, stop));
        (sink, task)
    }
}

/// What the loop sends: a sample (by value: no allocation per sample) or a marker.
enum Item {
    Sample(Sample, i64),
    Event(f64, Level, String),
    /// A safety trip: the reason.
    Trip(f64, String),
    /// A ready frame (loop timing).
    Json(f64, String),
    /// The run's prediction, before its first sample.
    Prediction(Vec<Sample>),
    /// The run's start on the wall clock, ns since the Unix epoch (its recording's).
    Start(u64),
}

/// The loop's live publisher: `try_send` into the run's bounded channel, dropping when it
/// is full; never waits. Also keeps the loop's markers for the store.
pub struct LiveSink {
    tx: mpsc::Sender<Item>,
    watchers: Arc<AtomicUsize>,
    /// Open Foxglove connections (they may watch any run).
    fox_clients: Arc<AtomicUsize>,
    fox: Arc<FoxHub>,
    counters: Arc<Counters>,
    realtime: bool,
    /// Samples dropped because the channel was full (each also counted in the hub's counters).
    pub dropped: u64,
    /// The loop's markers (run time, severity, text), stored as the run's events.
    pub events: Vec<(f64, Level, String)>,
    run: i64,
    /// The status broadcast: a safety trip is announced to every status subscriber at once.
    status: broadcast::Sender<Utf8Bytes>,
    loop_watch: LoopWatch,
    /// The level each of the loop's figures has reached (`LoopTimingMessage::figures`).
    loop_levels: [api::LoopLevel; 6],
}

/// What a run's loop timing is read against, and whether a figure's crossing into a worse
/// level is one of the run's events (on the rig: the crew must see it in the log too).
#[derive(Clone, Copy, Debug)]
pub struct LoopWatch {
    pub limits: api::LoopLimits,
    pub events: bool,
}

/// The `loop_timing` message of run `run` at run time `t` (an agent sends it without
/// `limits`: the server adds its own when it relays it).
pub fn loop_timing_message(
    run: i64,
    t: f64,
    timing: &LoopTiming,
    limits: Option<api::LoopLimits>,
) -> api::LoopTimingMessage {
    api::LoopTimingMessage {
        run,
        t,
        jitter_p50_us: timing.jitter_p50_us,
        jitter_p99_us: timing.jitter_p99_us,
        jitter_max_us: timing.jitter_max_us,
        overruns: timing.overruns,
        overruns_in_row_max: timing.overruns_in_row_max,
        steps: timing.steps,
        late_p50_us: timing.late_p50_us,
        late_p99_us: timing.late_p99_us,
        late_p999_us: timing.late_p999_us,
        late_max_us: timing.late_max_us,
        limits,
    }
}

/// The limits a run's loop timing is read against (docs/rig-protocol.md §4): its step h
/// (`backend.step_s`, else the simulated transducer's default) and `[rig.limits]`'s deadline
/// monitor, or the rig limits' defaults on a server without `[rig]`.
pub fn loop_limits(rig: Option<&rig::RigConfig>, plan: &plan::Plan) -> api::LoopLimits {
    let step_s = plan
        .config
        .overrides
        .get("backend.step_s")
        .and_then(serde_json::Value::as_f64)
        .filter(|h| h.is_finite() && *h > 0.0)
        .unwrap_or_else(|| sim::transducer::sim::SimConfig::default().step_s);
    let (limits, source) = match rig {
        Some(r) => (r.limits.clone(), api::LoopLimitsSource::Rig),
        None => (rig::config::RigLimits::default(), api::LoopLimitsSource::Default),
    };
    api::LoopLimits {
        period_us: step_s * 1e6,
        max_late_us: limits.max_late_ms * 1e3,
        max_overruns_in_row: limits.max_overruns_in_row,
        source,
    }
}

impl Telemetry for LiveSink {
    fn sample(&mut self, s: &Sample) {
        if !self.realtime
            && self.watchers.load(Ordering::Relaxed) == 0
            && self.fox_clients.load(Ordering::Relaxed) == 0
        {
            return;
        }
        if self.tx.try_send(Item::Sample(*s, now_us())).is_err() {
            self.dropped += 1;
            self.counters.loop_dropped();
        }
    }

    fn event(&mut self, t: f64, text: &str) {
        self.log(t, Level::Info, text);
    }

    fn log(&mut self, t: f64, level: Level, text: &str) {
        self.events.push((t, level, text.to_string()));
        let _ = self.tx.try_send(Item::Event(t, level, text.to_string()));
    }

    /// Stored as an error event, and sent at once as `{"type":"abort",…}` to the run's
    /// subscribers and on the status channel (server/README.md), and as a Foxglove error status.
    fn abort(&mut self, t: f64, reason: &str) {
        self.events.push((t, Level::Error, reason.to_string()));
        let _ = self.status.send(abort_frame(self.run, t, reason).into());
        self.fox.trip(self.run, t, reason);
        let _ = self.tx.try_send(Item::Trip(t, reason.to_string()));
    }

    fn prediction(&mut self, prediction: &[Sample]) {
        let _ = self.tx.try_send(Item::Prediction(prediction.to_vec()));
    }

    fn start(&mut self, start_unix_ns: u64) {
        let _ = self.tx.try_send(Item::Start(start_unix_ns));
    }

    /// About once a second: the loop's timing with its limits to the viewers; on a rig run a
    /// figure that reaches a worse level (past the period, at the rig's limit) is also a
    /// warning event, once per figure and level.
    fn timing(&mut self, t: f64, timing: &LoopTiming) {
        let limits = self.loop_watch.limits;
        let msg = loop_timing_message(self.run, t, timing, Some(limits));
        for (i, (name, figure, value)) in msg.figures().into_iter().enumerate() {
            let level = limits.level(figure, value);
            if level <= self.loop_levels[i] {
                continue;
            }
            self.loop_levels[i] = level;
            if self.loop_watch.events {
                let text = crossing_text(name, figure, value, &limits, level);
                self.log(t, Level::Warning, &text);
            }
        }
        if let Ok(text) = serde_json::to_string(&msg) {
            let _ = self.tx.try_send(Item::Json(t, text));
        }
    }
}

/// One sample as a client sees it: degrees and SI units in the names.
#[derive(Serialize)]
struct TelemetryFrame {
    r#type: &'static str,
    run: i64,
    t: f64,
    theta_deg: f64,
    theta_ref_deg: f64,
    q_deg_s: f64,
    q_ref_deg_s: f64,
    u_m_s: f64,
    w_m_s: f64,
    cav_deg: f64,
    cav_cmd_deg: f64,
    fin_deg: f64,
    fin_cmd_deg: f64,
    cav_n: f64,
    fin_n: f64,
    saturated: bool,
    gust_on: bool,
    /// Gust flow angle at the fins, deg.
    gust_angle_deg: f64,
    /// Wall clock when the loop published it, µs since the epoch.
    loop_us: i64,
    /// Wall clock when the server sent it to its subscribers, µs since the epoch.
    sent_us: i64,
    /// Real-time runs: the wall clock the sample was due at (run start + `t`), µs since the epoch.
    #[serde(skip_serializing_if = "Option::is_none")]
    due_us: Option<i64>,
}

/// The event of a loop-timing figure reaching `level`: the figure, its value and the limit.
fn crossing_text(
    name: &str,
    figure: api::LoopFigure,
    value: f64,
    limits: &api::LoopLimits,
    level: api::LoopLevel,
) -> String {
    let alarm = level == api::LoopLevel::Alarm;
    match figure {
        api::LoopFigure::Micros if alarm => format!(
            "loop timing: {name} {value:.0} µs reached the rig's max_late {:.0} µs",
            limits.max_late_us
        ),
        api::LoopFigure::Micros => {
            format!("loop timing: {name} {value:.0} µs is past the loop's period {:.0} µs", limits.period_us)
        }
        api::LoopFigure::OverrunsInRow if alarm => format!(
            "loop timing: {value:.0} overruns in a row, more than the rig's max_overruns_in_row {}",
            limits.max_overruns_in_row
        ),
        _ => format!("loop timing: {name} {value:.0} (steps a whole period late)"),
    }
}

fn abort_frame(run: i64, t: f64, reason: &str) -> String {
    json!({"type": "abort", "run": run, "reason": reason, "t": t}).to_string()
}

fn telemetry_frame(run: i64, s: &Sample, loop_us: i64, due_us: Option<i64>) -> Frame {
    let o = &s.obs;
    let f = TelemetryFrame {
        r#type: "telemetry",
        run,
        t: s.t,
        theta_deg: o.state.theta.to_degrees(),
        theta_ref_deg: s.theta_ref.to_degrees(),
        q_deg_s: o.state.q.to_degrees(),
        q_ref_deg_s: s.q_ref.to_degrees(),
        u_m_s: o.state.u,
        w_m_s: o.state.w,
        cav_deg: o.surfaces.cav.to_degrees(),
        cav_cmd_deg: s.cmd.cav.to_degrees(),
        fin_deg: o.surfaces.fin.to_degrees(),
        fin_cmd_deg: s.cmd.fin.to_degrees(),
        cav_n: o.forces.cav,
        fin_n: o.forces.fin,
        saturated: s.saturated,
        gust_on: s.gust.on,
        gust_angle_deg: o.gust_angle.to_degrees(),
        loop_us,
        sent_us: now_us(),
        due_us,
    };
    let text = serde_json::to_string(&f).unwrap_or_default();
    Frame { t: s.t, kind: FrameKind::Sample, text: text.into() }
}

async fn forward(
    run: i64,
    mut rx: mpsc::Receiver<Item>,
    tx: broadcast::Sender<Arc<Frame>>,
    history: Arc<Mutex<History>>,
    mut fox: RunPublisher,
    realtime: bool,
    stop: StopFlag,
) {
    // Real time: run time t is due at `origin + t` (the first item is due when it arrives).
    let mut origin: Option<(tokio::time::Instant, i64)> = None;
    while let Some(item) = rx.recv().await {
        let t = match &item {
            Item::Sample(s, _) => s.t,
            Item::Event(t, ..) | Item::Trip(t, _) | Item::Json(t, _) => *t,
            Item::Prediction(_) | Item::Start(_) => f64::NAN,
        };
        match item {
            Item::Prediction(p) => {
                fox.set_prediction(p);
                continue;
            }
            Item::Start(ns) => {
                fox.set_start_ns(ns);
                continue;
            }
            _ => {}
        }
        let mut due_us = None;
        if realtime {
            let t = t.max(0.0);
            let (start, start_us) = *origin.get_or_insert_with(|| {
                let back = std::time::Duration::from_secs_f64(t);
                (tokio::time::Instant::now() - back, now_us() - back.as_micros() as i64)
            });
            tokio::time::sleep_until(start + std::time::Duration::from_secs_f64(t)).await;
            if stop.load(Ordering::Relaxed) {
                break;
            }
            due_us = Some(start_us + (t * 1e6).round() as i64);
        }
        match &item {
            Item::Sample(s, _) => fox.sample(s),
            Item::Event(t, level, message) => fox.log(*t, *level, message),
            Item::Trip(t, reason) => fox.log(*t, Level::Error, reason),
            Item::Json(..) | Item::Prediction(_) | Item::Start(_) => {}
        }
        // Nobody watches and the history skips this sample: no frame to build.
        if let Item::Sample(s, _) = &item
            && tx.receiver_count() == 0
            && !history.lock().unwrap_or_else(PoisonError::into_inner).wants(s.t)
        {
            continue;
        }
        let frame = match item {
            Item::Sample(s, loop_us) => telemetry_frame(run, &s, loop_us, due_us),
            Item::Event(t, level, message) => {
                let text =
                    json!({"type": "event", "run": run, "t": t, "message": message, "level": level.name()})
                        .to_string();
                Frame { t, kind: FrameKind::Event, text: text.into() }
            }
            Item::Trip(t, reason) => {
                Frame { t, kind: FrameKind::Event, text: abort_frame(run, t, &reason).into() }
            }
            Item::Json(t, text) => Frame { t, kind: FrameKind::Timing, text: text.into() },
            Item::Prediction(_) | Item::Start(_) => continue,
        };
        publish(&tx, &history, frame);
    }
    fox.finish();
    let end = json!({"type": "end", "run": run}).to_string();
    let _ = tx.send(Arc::new(Frame { t: f64::INFINITY, kind: FrameKind::End, text: end.into() }));
}

/// A client message.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ClientMessage {
    op: String,
    channel: String,
    #[serde(default)]
    run: Option<i64>,
    #[serde(default)]
    rate_hz: Option<f64>,
    /// The history's samples coarse first, then the ones between (see the module's doc).
    #[serde(default)]
    coarse_first: bool,
}

/// A subscription asked for on connect or by message.
#[derive(Clone, Debug, PartialEq)]
pub enum Want {
    Status,
    Telemetry { run: i64, rate_hz: Option<f64> },
}

/// What the WebSocket handler needs to know about a run before subscribing to it.
pub type RunLookup = Arc<
    dyn Fn(i64) -> std::pin::Pin<Box<dyn std::future::Future<Output = Option<RunStatus>> + Send>>
        + Send
        + Sync,
>;

fn error_text(code: &str, message: &str) -> Message {
    Message::Text(json!({"type": "error", "code": code, "message": message}).to_string().into())
}

/// Serves one WebSocket connection until the client leaves or the server shuts down.
pub async fn connection(
    socket: WebSocket,
    hub: Arc<Hub>,
    lookup: RunLookup,
    initial: Vec<Want>,
    max_subscriptions: usize,
    revoked: Option<Revoked>,
) {
    hub.counters.connected();
    let _open = OpenClient(hub.counters.clone());
    let (mut sink, mut stream) = socket.split();
    let (out, mut out_rx) = mpsc::channel::<Message>(CLIENT_QUEUE);
    let writer = tokio::spawn(async move {
        while let Some(m) = out_rx.recv().await {
            if sink.send(m).await.is_err() {
                break;
            }
        }
        let _ = sink.close().await;
    });
    let mut conn = Conn {
        hub: hub.clone(),
        lookup,
        out: out.clone(),
        status: None,
        runs: HashMap::new(),
        max_subscriptions,
    };
    for w in initial {
        conn.subscribe(w).await;
    }
    let mut shutdown = hub.shutdown.subscribe();
    let mut closing = *shutdown.borrow_and_update();
    let mut revoked = revoked.unwrap_or_else(|| Box::pin(std::future::pending()));
    while !closing {
        tokio::select! {
            _ = &mut revoked => {
                let frame = axum::extract::ws::CloseFrame {
                    code: axum::extract::ws::close_code::POLICY,
                    reason: "the API token was revoked".into(),
                };
                let _ = out.try_send(Message::Close(Some(frame)));
                break;
            }
            msg = stream.next() => match msg {
                Some(Ok(Message::Text(t))) => conn.handle(t.as_str()).await,
                Some(Ok(Message::Binary(_))) => {
                    let _ = out.send(error_text("invalid_request", "send text frames of JSON")).await;
                }
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                Some(Ok(_)) => {}
            },
            _ = shutdown.changed() => closing = true,
        }
    }
    conn.clear();
    drop(conn);
    drop(out);
    // Flush what is queued, but never wait long on a client that does not read.
    let abort = writer.abort_handle();
    if tokio::time::timeout(CLOSE_GRACE, writer).await.is_err() {
        abort.abort();
    }
}

/// Counts a connection out of `hssv_ws_clients` however it ends.
struct OpenClient(Arc<Counters>);

impl Drop for OpenClient {
    fn drop(&mut self) {
        self.0.disconnected();
    }
}

struct Conn {
    /// Most subscriptions this connection may hold (`limits.ws_subscriptions`).
    max_subscriptions: usize,
    hub: Arc<Hub>,
    lookup: RunLookup,
    out: mpsc::Sender<Message>,
    status: Option<tokio::task::JoinHandle<()>>,
    /// Each telemetry subscription's task and the rate its client asks for, Hz.
    runs: HashMap<i64, (tokio::task::JoinHandle<()>, watch::Sender<f64>)>,
}

impl Conn {
    fn clear(&mut self) {
        if let Some(t) = self.status.take() {
            t.abort();
        }
        for (_, (t, _)) in self.runs.drain() {
            t.abort();
        }
    }

    async fn reply(&self, v: serde_json::Value) {
        let _ = self.out.send(Message::Text(v.to_string().into())).await;
    }

    async fn handle(&mut self, text: &str) {
        let msg: ClientMessage = match serde_json::from_str(text) {
            Ok(m) => m,
            Err(e) => {
                let code = if e.is_data() { "invalid_request" } else { "invalid_json" };
                let hint = "expected {\"op\":\"subscribe\"|\"unsubscribe\",\"channel\":\"status\"|\"telemetry\",\"run\":ID,\"rate_hz\":R}";
                let _ = self.out.send(error_text(code, &format!("{e}; {hint}"))).await;
                return;
            }
        };
        let want = match (msg.channel.as_str(), msg.run) {
            ("status", _) => Want::Status,
            ("telemetry", Some(run)) => Want::Telemetry { run, rate_hz: msg.rate_hz },
            ("telemetry", None) => {
                let _ = self
                    .out
                    .send(error_text("invalid_request", "a telemetry subscription needs \"run\": ID"))
                    .await;
                return;
            }
            (other, _) => {
                let m = format!("unknown channel '{other}' (use status or telemetry)");
                let _ = self.out.send(error_text("invalid_request", &m)).await;
                return;
            }
        };
        match msg.op.as_str() {
            "subscribe" => self.subscribe_with(want, msg.coarse_first).await,
            "unsubscribe" => self.unsubscribe(want).await,
            "rate" => self.set_rate(want).await,
            other => {
                let m = format!("unknown op '{other}' (use subscribe, unsubscribe or rate)");
                let _ = self.out.send(error_text("invalid_request", &m)).await;
            }
        }
    }

    async fn unsubscribe(&mut self, want: Want) {
        match want {
            Want::Status => {
                if let Some(t) = self.status.take() {
                    t.abort();
                }
                self.reply(json!({"type": "unsubscribed", "channel": "status"})).await;
            }
            Want::Telemetry { run, .. } => {
                if let Some((t, _)) = self.runs.remove(&run) {
                    t.abort();
                }
                self.reply(json!({"type": "unsubscribed", "channel": "telemetry", "run": run})).await;
            }
        }
    }

    /// Changes the rate of a telemetry subscription held (a client that falls behind asks
    /// for fewer samples), without sending its history again.
    async fn set_rate(&mut self, want: Want) {
        let Want::Telemetry { run, rate_hz: Some(rate) } = want else {
            let m = "a rate change needs \"channel\": \"telemetry\", \"run\": ID and \"rate_hz\": R";
            let _ = self.out.send(error_text("invalid_request", m)).await;
            return;
        };
        if !(rate.is_finite() && rate > 0.0 && rate <= self.hub.max_rate_hz) {
            let m = format!("rate_hz must be > 0 and <= {} Hz, got {rate}", self.hub.max_rate_hz);
            let _ = self.out.send(error_text("invalid_request", &m)).await;
            return;
        }
        let Some((_, asked)) = self.runs.get(&run) else {
            let m = format!("no telemetry subscription to run {run} on this connection");
            let _ = self.out.send(error_text("not_found", &m)).await;
            return;
        };
        asked.send_replace(rate);
        self.reply(json!({"type": "rate", "run": run, "rate_hz": rate, "asked_hz": rate})).await;
    }

    /// Subscriptions held now.
    fn held(&self) -> usize {
        usize::from(self.status.is_some()) + self.runs.len()
    }

    async fn subscribe(&mut self, want: Want) {
        self.subscribe_with(want, false).await;
    }

    async fn subscribe_with(&mut self, want: Want, coarse_first: bool) {
        let new = match &want {
            Want::Status => self.status.is_none(),
            Want::Telemetry { run, .. } => !self.runs.contains_key(run),
        };
        if new && self.held() >= self.max_subscriptions {
            let m = format!(
                "this connection holds {} subscriptions, the most allowed (limits.ws_subscriptions); \
                 unsubscribe from one first",
                self.held()
            );
            let _ = self.out.send(error_text("too_many_subscriptions", &m)).await;
            return;
        }
        match want {
            Want::Status => {
                if self.status.is_none() {
                    let rx = self.hub.subscribe_status();
                    self.status = Some(tokio::spawn(forward_status(rx, self.out.clone())));
                }
                self.reply(json!({"type": "subscribed", "channel": "status"})).await;
            }
            Want::Telemetry { run, rate_hz } => {
                let rate = rate_hz.unwrap_or(self.hub.default_rate_hz);
                if !(rate.is_finite() && rate > 0.0 && rate <= self.hub.max_rate_hz) {
                    let m = format!("rate_hz must be > 0 and <= {} Hz, got {rate}", self.hub.max_rate_hz);
                    let _ = self.out.send(error_text("invalid_request", &m)).await;
                    return;
                }
                let Some(status) = (self.lookup)(run).await else {
                    let _ =
                        self.out.send(error_text("not_found", &format!("run {run} does not exist"))).await;
                    return;
                };
                if let Some((t, _)) = self.runs.remove(&run) {
                    t.abort();
                }
                let mut status = status;
                let mut sub = None;
                if !status.is_final() {
                    let s = self.hub.subscribe_run(run);
                    // The run may have ended between the look-up and the subscription.
                    status = (self.lookup)(run).await.unwrap_or(RunStatus::Interrupted);
                    if status.is_final() {
                        drop(s);
                        self.hub.close_run(run);
                    } else {
                        sub = Some(s);
                    }
                }
                // The acknowledgement goes first; the history and the live frames follow it.
                self.reply(json!({
                    "type": "subscribed", "channel": "telemetry", "run": run,
                    "rate_hz": rate, "status": status.as_str(),
                }))
                .await;
                if let Some(sub) = sub {
                    let (asked, asked_rx) = watch::channel(rate);
                    let counters = self.hub.counters.clone();
                    let task = forward_run(sub, self.out.clone(), asked_rx, run, coarse_first, counters);
                    self.runs.insert(run, (tokio::spawn(task), asked));
                }
            }
        }
    }
}

async fn forward_status(mut rx: broadcast::Receiver<Utf8Bytes>, out: mpsc::Sender<Message>) {
    loop {
        match rx.recv().await {
            Ok(text) => {
                // Status changes are few: wait for room (this client's task only) rather than drop.
                if out.send(Message::Text(text)).await.is_err() {
                    break;
                }
            }
            Err(broadcast::error::RecvError::Lagged(n)) => {
                let m = json!({"type": "lagged", "channel": "status", "dropped": n}).to_string();
                let _ = out.try_send(Message::Text(m.into()));
            }
            Err(broadcast::error::RecvError::Closed) => break,
        }
    }
}

/// The history's frames a subscription at `period` gets (decimated like the live samples),
/// in the order they are sent: oldest first; or with `coarse_first`, the events, the loop
/// timing and every `stride`-th sample first (about [`COARSE_SAMPLES`]), then the
/// samples between them. The second part's length is returned beside.
fn history_order(
    history: &[Arc<Frame>],
    period: f64,
    next_t: &mut f64,
    coarse_first: bool,
) -> (Vec<Arc<Frame>>, usize) {
    let kept: Vec<Arc<Frame>> = history
        .iter()
        .filter(|f| {
            if f.kind != FrameKind::Sample {
                return true;
            }
            if f.t + 1e-9 < *next_t {
                return false;
            }
            *next_t = f.t + period;
            true
        })
        .cloned()
        .collect();
    let samples = kept.iter().filter(|f| f.kind == FrameKind::Sample).count();
    if !coarse_first || samples <= COARSE_SAMPLES {
        return (kept, 0);
    }
    let stride = samples.div_ceil(COARSE_SAMPLES);
    let (mut coarse, mut fine) = (Vec::with_capacity(kept.len()), Vec::with_capacity(samples));
    let mut i = 0;
    for f in kept {
        if f.kind != FrameKind::Sample {
            coarse.push(f);
            continue;
        }
        // The last sample is in the coarse part too: the first picture reaches the join.
        if i % stride == 0 || i + 1 == samples {
            coarse.push(f);
        } else {
            fine.push(f);
        }
        i += 1;
    }
    let refine = fine.len();
    coarse.extend(fine);
    (coarse, refine)
}

/// Sends a run's history to one client as `history` messages of at most [`HISTORY_CHUNK`]
/// frames, decimated like the live samples (coarse first if asked: [`history_order`]); waits
/// for room in this client's queue only. False when the client has gone.
async fn send_history(
    history: &[Arc<Frame>],
    out: &mpsc::Sender<Message>,
    run: i64,
    period: f64,
    next_t: &mut f64,
    coarse_first: bool,
) -> bool {
    let (kept, refine) = history_order(history, period, next_t, coarse_first);
    let first = kept.len() - refine;
    let chunks = first.div_ceil(HISTORY_CHUNK).max(1) + refine.div_ceil(HISTORY_CHUNK);
    let (head, tail) = kept.split_at(first);
    let parts = head
        .chunks(HISTORY_CHUNK)
        .chain(head.is_empty().then_some(&[][..]))
        .map(|c| (c, false))
        .chain(tail.chunks(HISTORY_CHUNK).map(|c| (c, true)));
    for (i, (chunk, fills)) in parts.enumerate() {
        let mut text = format!("{{\"type\":\"history\",\"run\":{run},\"frames\":[");
        for (j, f) in chunk.iter().enumerate() {
            if j > 0 {
                text.push(',');
            }
            text.push_str(f.text.as_str());
        }
        let refine = if fills { ",\"refine\":true" } else { "" };
        text.push_str(&format!("]{refine},\"done\":{}}}", i + 1 == chunks));
        if out.send(Message::Text(text.into())).await.is_err() {
            return false;
        }
    }
    true
}

/// Live frames one client may have waiting beyond its socket queue; past it the oldest
/// waiting sample is dropped (events and the end are kept).
const CLIENT_BACKLOG: usize = 64;
/// A client that falls behind gets its samples at no less than 1/MAX_SLOWDOWN of its rate.
const MAX_SLOWDOWN: u32 = 8;
/// Run time between two changes of a client's rate, s.
const RATE_STEP_S: f64 = 1.0;

/// The frames waiting for one client's queue, newest kept: pushing past [`CLIENT_BACKLOG`]
/// drops the oldest sample.
struct Backlog {
    frames: std::collections::VecDeque<Arc<Frame>>,
}

impl Backlog {
    /// Adds `f`; true when that dropped an older sample.
    fn push(&mut self, f: Arc<Frame>) -> bool {
        self.frames.push_back(f);
        if self.frames.len() <= CLIENT_BACKLOG {
            return false;
        }
        match self.frames.iter().position(|x| x.kind == FrameKind::Sample) {
            Some(i) => {
                self.frames.remove(i);
                true
            }
            None => false,
        }
    }
}

/// A client's live rate: halved while it falls behind, doubled back once its queue drained.
struct Rate {
    asked_hz: f64,
    slowdown: u32,
    /// Run time of the last change.
    changed_t: f64,
}

impl Rate {
    fn period(&self) -> f64 {
        f64::from(self.slowdown) / self.asked_hz
    }

    /// The new rate, Hz, when `behind` (or caught up) at run time `t` changes it.
    fn update(&mut self, t: f64, behind: bool, drained: bool) -> Option<f64> {
        if !(t - self.changed_t >= RATE_STEP_S || self.changed_t.is_nan()) {
            return None;
        }
        let next = if behind {
            (self.slowdown * 2).min(MAX_SLOWDOWN)
        } else if drained {
            (self.slowdown / 2).max(1)
        } else {
            self.slowdown
        };
        if next == self.slowdown {
            return None;
        }
        self.slowdown = next;
        self.changed_t = t;
        Some(self.asked_hz / f64::from(next))
    }
}

async fn forward_run(
    mut sub: RunSubscription,
    out: mpsc::Sender<Message>,
    asked: watch::Receiver<f64>,
    run: i64,
    coarse_first: bool,
    counters: Arc<Counters>,
) {
    let rate_hz = *asked.borrow();
    let mut next_t = f64::NEG_INFINITY;
    let mut dropped: u64 = 0;
    let history = std::mem::take(&mut sub.history);
    if !send_history(&history, &out, run, 1.0 / rate_hz, &mut next_t, coarse_first).await {
        return;
    }
    drop(history);
    let mut backlog = Backlog { frames: std::collections::VecDeque::new() };
    let mut rate = Rate { asked_hz: rate_hz, slowdown: 1, changed_t: f64::NAN };
    let mut open = true;
    loop {
        tokio::select! {
            biased;
            permit = out.reserve(), if !backlog.frames.is_empty() => {
                let Ok(permit) = permit else { break };
                let Some(f) = backlog.frames.pop_front() else { continue };
                permit.send(Message::Text(f.text.clone()));
                if f.kind == FrameKind::End {
                    break;
                }
            }
            r = sub.rx.recv(), if open => match r {
                Ok(frame) => {
                    if frame.kind == FrameKind::Sample {
                        if frame.t + 1e-9 < next_t {
                            continue;
                        }
                        rate.asked_hz = *asked.borrow();
                        next_t = frame.t + rate.period();
                        let behind = !backlog.frames.is_empty();
                        let drained = out.capacity() == out.max_capacity();
                        if let Some(hz) = rate.update(frame.t, behind, drained) {
                            let m = json!({"type": "rate", "run": run, "rate_hz": hz, "asked_hz": rate.asked_hz});
                            if backlog.push(Arc::new(Frame { t: frame.t, kind: FrameKind::Event, text: m.to_string().into() })) {
                                // A frame this message pushed out is dropped like any other.
                                dropped += 1;
                                counters.dropped(1);
                            }
                        }
                    }
                    let end = frame.kind == FrameKind::End;
                    let waiting = if backlog.frames.is_empty() {
                        match out.try_send(Message::Text(frame.text.clone())) {
                            Ok(()) => None,
                            Err(mpsc::error::TrySendError::Full(_)) => Some(frame),
                            Err(mpsc::error::TrySendError::Closed(_)) => break,
                        }
                    } else {
                        Some(frame)
                    };
                    if let Some(f) = waiting
                        && backlog.push(f)
                    {
                        dropped += 1;
                        counters.dropped(1);
                    }
                    if end {
                        if backlog.frames.is_empty() {
                            break;
                        }
                        open = false;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    dropped += n;
                    counters.dropped(n);
                }
                Err(broadcast::error::RecvError::Closed) => open = false,
            },
            else => break,
        }
        if dropped > 0 && backlog.frames.is_empty() && out.capacity() > CLIENT_QUEUE / 2 {
            let m =
                json!({"type": "lagged", "channel": "telemetry", "run": run, "dropped": dropped}).to_string();
            if out.try_send(Message::Text(m.into())).is_ok() {
                dropped = 0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_rig_runs_loop_timing_carries_its_limits_and_each_crossing_is_one_warning_event() {
        let hub = Arc::new(Hub::new(50.0, 1000.0, 10_000));
        let limits = api::LoopLimits {
            period_us: 1000.0,
            max_late_us: 20_000.0,
            max_overruns_in_row: 50,
            source: api::LoopLimitsSource::Rig,
        };
        let stop = StopFlag::default();
        let (mut rig, _task) = hub.start_run(1, true, 100, stop.clone(), LoopWatch { limits, events: true });
        let (mut sim, _task2) = hub.start_run(2, true, 100, stop, LoopWatch { limits, events: false });
        let clean =
            LoopTiming { jitter_p99_us: 40.0, late_max_us: 60.0, steps: 1000, ..LoopTiming::default() };
        let trouble = LoopTiming {
            jitter_p99_us: 2700.0,
            jitter_max_us: 12_793.0,
            late_max_us: 25_000.0,
            overruns: 8943,
            steps: 60_000,
            ..clean
        };
        for sink in [&mut rig, &mut sim] {
            sink.timing(1.0, &clean);
            sink.timing(2.0, &trouble);
            sink.timing(3.0, &trouble);
        }
        let texts: Vec<&str> = rig.events.iter().map(|(_, _, t)| t.as_str()).collect();
        assert!(rig.events.iter().all(|(t, l, _)| *t == 2.0 && *l == Level::Warning), "{:?}", rig.events);
        assert_eq!(texts.len(), 4, "late max, jitter p99 and max, overruns: once each: {texts:?}");
        assert!(
            texts.contains(&"loop timing: step start late max 25000 µs reached the rig's max_late 20000 µs"),
            "{texts:?}"
        );
        assert!(
            texts.contains(&"loop timing: loop jitter p99 2700 µs is past the loop's period 1000 µs"),
            "{texts:?}"
        );
        assert!(sim.events.is_empty(), "a simulated run's timing is coloured, not logged: {:?}", sim.events);
    }

    /// The stamps status messages carry: RFC 3339 in UTC with milliseconds, on both sides of
    /// the epoch.
    #[test]
    fn a_stamp_is_rfc3339_in_utc_with_milliseconds_before_and_after_the_epoch() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(rfc3339(951_782_400_000), "2000-02-29T00:00:00.000Z");
        assert_eq!(rfc3339(-1), "1969-12-31T23:59:59.999Z");
        let ms = crate::time::now_ms();
        assert!(now_us() / 1000 >= ms && ms > 1_700_000_000_000);
    }

    /// A watched fast run whose forwarder has not drained its channel: every sample past
    /// its capacity is dropped by the sink, never waited for, and counted in this hub's
    /// counters as it happens (a second hub counts nothing of it).
    #[tokio::test(flavor = "current_thread")]
    async fn a_full_live_channel_drops_samples_and_its_hub_counts_each_one() {
        use crate::counters::Counts;
        let hub = Arc::new(Hub::new(50.0, 1000.0, 10_000));
        let other = Hub::new(50.0, 1000.0, 10_000);
        let _watching = hub.subscribe_run(7);
        let limits = loop_limits(None, &plan::Plan::default());
        let stop = StopFlag::default();
        let (mut sink, _task) = hub.start_run(7, false, 0, stop, LoopWatch { limits, events: false });
        // The forwarder cannot run on this thread until the test yields: the channel only fills.
        for k in 0..FAST_RUN_CHANNEL + 10 {
            sink.sample(&Sample { t: k as f64 * 1e-3, ..Sample::default() });
        }
        assert_eq!(sink.dropped, 10);
        assert_eq!(hub.counters.read(), Counts { loop_dropped_frames: 10, ..Counts::default() });
        assert_eq!(other.counters.read(), Counts::default());
    }

    fn frame(t: f64, kind: FrameKind) -> Arc<Frame> {
        Arc::new(Frame { t, kind, text: format!("{{\"t\":{t}}}").into() })
    }

    #[test]
    fn a_coarse_first_history_spans_the_run_at_once_then_fills_in_every_sample_once() {
        let mut history: Vec<Arc<Frame>> =
            (0..1000).map(|i| frame(f64::from(i) * 0.02, FrameKind::Sample)).collect();
        history.insert(300, frame(5.99, FrameKind::Event));
        let (plain, refine) = history_order(&history, 0.02, &mut { f64::NEG_INFINITY }, false);
        assert_eq!((plain.len(), refine), (1001, 0), "oldest first, all of it");
        let mut next_t = f64::NEG_INFINITY;
        let (order, refine) = history_order(&history, 0.02, &mut next_t, true);
        let coarse = &order[..order.len() - refine];
        let samples: Vec<f64> = coarse.iter().filter(|f| f.kind == FrameKind::Sample).map(|f| f.t).collect();
        assert!(samples.len() <= COARSE_SAMPLES + 1, "{} coarse samples", samples.len());
        assert_eq!(
            (samples[0], *samples.last().unwrap()),
            (0.0, 19.98),
            "the coarse part spans the whole run"
        );
        assert!(coarse.iter().any(|f| f.kind == FrameKind::Event), "events come with the coarse part");
        let mut all: Vec<f64> = order.iter().filter(|f| f.kind == FrameKind::Sample).map(|f| f.t).collect();
        all.sort_by(f64::total_cmp);
        all.dedup();
        assert_eq!(all.len(), 1000, "every sample once");
        assert!((next_t - 20.0).abs() < 1e-9, "live resumes after the last sample: {next_t}");
    }

    #[test]
    fn a_clients_backlog_drops_its_oldest_samples_and_keeps_events_and_the_end() {
        let mut b = Backlog { frames: std::collections::VecDeque::new() };
        let mut dropped = 0;
        for i in 0..200 {
            let kind = if i % 50 == 10 { FrameKind::Event } else { FrameKind::Sample };
            dropped += usize::from(b.push(frame(f64::from(i), kind)));
        }
        b.push(frame(f64::INFINITY, FrameKind::End));
        assert!(b.frames.len() <= CLIENT_BACKLOG + 1, "{} waiting", b.frames.len());
        assert!(dropped >= 200 - CLIENT_BACKLOG - 4, "{dropped} dropped");
        let samples: Vec<f64> =
            b.frames.iter().filter(|f| f.kind == FrameKind::Sample).map(|f| f.t).collect();
        assert_eq!(*samples.last().unwrap(), 199.0, "the newest kept");
        assert!(samples[0] > 100.0, "the oldest gone: {}", samples[0]);
        let events: Vec<f64> = b.frames.iter().filter(|f| f.kind == FrameKind::Event).map(|f| f.t).collect();
        assert_eq!(events, [10.0, 60.0, 110.0, 160.0], "every event kept");
        assert_eq!(b.frames.back().unwrap().kind, FrameKind::End, "the end kept");
    }

    #[test]
    fn a_client_that_falls_behind_gets_half_the_rate_down_to_an_eighth_then_all_of_it_back() {
        let mut r = Rate { asked_hz: 50.0, slowdown: 1, changed_t: f64::NAN };
        assert_eq!(r.update(0.0, true, false), Some(25.0));
        assert_eq!(r.update(0.5, true, false), None, "at most one change a second");
        let halved: Vec<Option<f64>> = (1..6).map(|t| r.update(f64::from(t), true, false)).collect();
        assert_eq!(halved, [Some(12.5), Some(6.25), None, None, None], "never below an eighth");
        assert!((r.period() - 8.0 / 50.0).abs() < 1e-12);
        assert_eq!(r.update(6.0, false, false), None, "not drained: no change");
        let back: Vec<Option<f64>> = (7..11).map(|t| r.update(f64::from(t), false, true)).collect();
        assert_eq!(back, [Some(12.5), Some(25.0), Some(50.0), None]);
    }

    #[test]
    fn a_history_keeps_the_whole_run_in_bounded_memory_with_its_events_in_order() {
        let mut h = History::new(50.0, 100);
        for i in 0..20_000 {
            let t = f64::from(i) * 1e-3;
            h.push(&frame(t, FrameKind::Sample));
            if i % 5000 == 2500 {
                h.push(&frame(t, FrameKind::Event));
            }
            if i % 1000 == 0 {
                h.push(&frame(t, FrameKind::Timing));
            }
        }
        assert!(h.samples.len() < 100, "{} samples kept", h.samples.len());
        assert_eq!(h.samples[0].t, 0.0, "from the start");
        assert!(h.samples.last().unwrap().t > 19.0, "to the end: {}", h.samples.last().unwrap().t);
        let gaps: Vec<f64> = h.samples.windows(2).map(|w| w[1].t - w[0].t).collect();
        assert!(gaps.iter().all(|g| *g > 0.15 && *g < 0.45), "evenly thinned: {gaps:?}");
        assert_eq!(h.last_t, Some(19.999));
        let frames = h.frames();
        let events: Vec<f64> = frames.iter().filter(|f| f.kind == FrameKind::Event).map(|f| f.t).collect();
        assert_eq!(events, [2.5, 7.5, 12.5, 17.5], "every event");
        let timing: Vec<f64> = frames.iter().filter(|f| f.kind == FrameKind::Timing).map(|f| f.t).collect();
        assert_eq!(timing, [19.0], "the latest timing only, last");
        let t: Vec<f64> = frames.iter().filter(|f| f.kind != FrameKind::Timing).map(|f| f.t).collect();
        assert!(t.windows(2).all(|w| w[0] <= w[1]), "oldest first: {t:?}");
    }
}
