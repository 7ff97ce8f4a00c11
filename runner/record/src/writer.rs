//! The recorder: one MCAP file per run, written as `NAME.part` chunk by chunk and renamed to
//! `NAME` when finished, so a crash leaves a readable file up to the last flushed chunk.

use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};

use super::body;
use super::mcap_file::{Compression, McapFile};
use super::meta::{self, Results, RunInfo};
use super::notes::{Note, NoteInbox};
use super::schema::{self, CHANNELS, Level};
use crate::{Error, Result};
use sim::engine::{Sample, Telemetry};

/// Run time between chunk flushes, s: what a crash can lose at most.
pub const FLUSH_PERIOD_S: f64 = 1.0;
/// Default compression of the chunks: zstd's fast mode [`ZSTD_LEVEL`]. On a run's CDR it is
/// about as fast as the LZ4 frame, with files a tenth smaller; LZ4 and stored chunks are there
/// on request ([`Recorder::with_compression`]; docs/performance.md, "Recording: CDR against JSON").
pub const COMPRESSION: Compression = Compression::Zstd(ZSTD_LEVEL);
/// zstd's level for the default compression (negative: zstd's fast modes).
pub const ZSTD_LEVEL: i32 = -3;
/// A chunk is closed early when its uncompressed records pass this size, bytes.
const CHUNK_LIMIT: usize = 1 << 20;

// Channel slots: the order of `schema::CHANNELS`, then the event log.
const SAMPLE: usize = 0;
const PREDICTION: usize = 1;
const EVENTS: usize = 2;
/// The tunnel's conditions: its channel is added with the first reading (id 0 until then).
const CONDITIONS: usize = 3;
/// The crew's notes: added with the first note, like the conditions.
const NOTES: usize = 4;
const SLOTS: usize = 5;

/// Records one run into an MCAP file (implements [`Telemetry`]). Never panics and never
/// blocks on errors: the first error stops the recording and is returned by [`Recorder::finish`].
pub struct Recorder {
    file: Option<McapFile>,
    path: PathBuf,
    part: PathBuf,
    ids: [u16; SLOTS],
    seq: [u32; SLOTS],
    prediction: std::sync::Arc<Vec<Sample>>,
    samples: u64,
    flush_period_s: f64,
    last_flush_t: f64,
    /// The run's start on the wall clock, ns since the Unix epoch (added to every log time).
    start_ns: u64,
    durable: bool,
    error: Option<Error>,
    /// The `foxglove.Log` schema's id (the events' and the notes').
    log_schema: u16,
    /// Where the crew's notes come in while the run flies.
    notes: Option<NoteInbox>,
}

/// Log time of `t` seconds from the run start, ns (negative or NaN times give 0).
#[inline]
pub fn log_time_ns(t: f64) -> u64 {
    if t > 0.0 { (t * 1e9).round() as u64 } else { 0 }
}

/// `path` with `.part` appended: where the run is written until it is finished.
pub fn part_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".part");
    PathBuf::from(s)
}

impl Recorder {
    /// Creates `PATH.part`, writes the `run` metadata, the schemas and channels, and flushes
    /// them, so even a run that dies at once leaves a readable file. Fails (and removes the
    /// `.part`) if the file cannot be created or written.
    pub fn new(path: impl AsRef<Path>, info: &RunInfo) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let part = part_path(&path);
        let (file, ids, log_schema) = open(&part, info).map_err(|source| {
            // Nothing useful was written: leave no empty `.part` behind.
            let _ = std::fs::remove_file(&part);
            io_err(&part, source)
        })?;
        Ok(Self {
            file: Some(file),
            path,
            part,
            ids,
            seq: [0; SLOTS],
            prediction: Default::default(),
            samples: 0,
            flush_period_s: FLUSH_PERIOD_S,
            last_flush_t: 0.0,
            start_ns: info.start_unix_ns,
            durable: false,
            error: None,
            log_schema,
            notes: None,
        })
    }

    /// Records the notes that come into `inbox` while the run flies (`/notes`), each when the
    /// next sample is recorded, and the last ones when the run is finished.
    pub fn with_notes(mut self, inbox: NoteInbox) -> Self {
        self.notes = Some(inbox);
        self
    }

    /// Writes one note of the crew (`/notes`) stamped when it was written; the channel is
    /// added with the first.
    pub fn note(&mut self, n: &Note) {
        let Some(f) = self.file.as_mut() else { return };
        if self.ids[NOTES] == 0 {
            self.ids[NOTES] = f.add_channel(self.log_schema, schema::NOTES_TOPIC, "json");
        }
        let ns = u64::try_from(n.at_unix_ms).unwrap_or(0).saturating_mul(1_000_000);
        self.put(NOTES, ns, |b| body::note_json(b, ns, &n.author, &n.text));
    }

    /// Writes every note waiting in the inbox.
    fn take_notes(&mut self) {
        while let Some(n) = self.notes.as_ref().and_then(NoteInbox::try_next) {
            self.note(&n);
        }
    }

    /// The nonlinear prediction of the run: its sample `i` is recorded with the run's sample `i`.
    pub fn with_prediction(mut self, prediction: impl Into<std::sync::Arc<Vec<Sample>>>) -> Self {
        self.prediction = prediction.into();
        self
    }

    /// Run time between chunk flushes, s (default [`FLUSH_PERIOD_S`]); 0 flushes every sample.
    pub fn with_flush_period(mut self, seconds: f64) -> Self {
        self.flush_period_s = seconds;
        self
    }

    /// zstd at `level` for the chunks from now on (default [`ZSTD_LEVEL`]): e.g. 1 or 3 for
    /// smaller files where CPU does not matter (a single rig run).
    pub fn with_zstd_level(self, level: i32) -> Self {
        self.with_compression(Compression::Zstd(level))
    }

    /// The compression of the chunks from now on (default [`COMPRESSION`]).
    pub fn with_compression(mut self, compression: Compression) -> Self {
        if let Some(f) = self.file.as_mut()
            && let Err(e) = f.set_compression(compression)
        {
            self.fail(e);
        }
        self
    }

    /// Also fsync the file before the rename in `finish` (rig runs: survives a power cut).
    /// Off by default so simulated sweeps are not bound by disk latency.
    pub fn durable(mut self, yes: bool) -> Self {
        self.durable = yes;
        self
    }

    /// Where the finished recording will be.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Where the recording is written until it is finished.
    pub fn part_path(&self) -> &Path {
        &self.part
    }

    /// Samples received so far (recorded or not).
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// The first error, if recording has stopped.
    pub fn error(&self) -> Option<&Error> {
        self.error.as_ref()
    }

    /// Writes a `foxglove.Log` message at `t` s from the run start.
    pub fn log(&mut self, t: f64, level: Level, message: &str) {
        let ns = self.wall_ns(t);
        self.put(EVENTS, ns, |b| body::log_json(b, ns, level, message));
    }

    /// Writes one reading of the tunnel's conditions (`/conditions`) stamped `at_unix_ns`, the
    /// wall clock of the reading; the channel and its schema are added with the first.
    pub fn conditions(&mut self, at_unix_ns: u64, m: &body::ConditionsMsg) {
        let Some(f) = self.file.as_mut() else { return };
        if self.ids[CONDITIONS] == 0 {
            let def = schema::CONDITIONS;
            let id = f.add_schema(def.schema, schema::ROS2MSG, schema::ros2msg(&def).as_bytes());
            self.ids[CONDITIONS] = f.add_channel(id, def.topic, schema::CDR);
        }
        self.put(CONDITIONS, at_unix_ns, |b| body::conditions_cdr(b, m));
    }

    /// Records a run that was flown without a recorder: every sample of `trace` with the
    /// prediction, and each event of `events` (time from the start, level, text) before the
    /// first sample at or after its time.
    pub fn replay(&mut self, trace: &[Sample], events: &[(f64, Level, String)]) {
        let mut pending = events.iter().peekable();
        for smp in trace {
            while let Some((t, level, text)) =
                pending.next_if(|e| e.0.partial_cmp(&smp.t) != Some(std::cmp::Ordering::Greater))
            {
                Recorder::log(self, *t, *level, text);
            }
            self.sample(smp);
        }
        for (t, level, text) in pending {
            Recorder::log(self, *t, *level, text);
        }
    }

    /// Log time of `t` s from the run start: the run's start on the wall clock plus `t`.
    #[inline]
    fn wall_ns(&self, t: f64) -> u64 {
        self.start_ns.saturating_add(log_time_ns(t))
    }

    /// Closes the current chunk and hands it to the OS: a crash from here on loses nothing before.
    pub fn flush(&mut self) {
        if let Some(f) = self.file.as_mut()
            && let Err(e) = f.flush()
        {
            self.fail(e);
        }
    }

    /// Writes the `results` record (if given) and the summary, then renames `PATH.part` to
    /// `PATH`. Returns the first error of the run instead, leaving the `.part` file in place.
    pub fn finish(mut self, results: Option<&Results>) -> Result<PathBuf> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        self.take_notes();
        let mut f = self.file.take().ok_or_else(|| Error::Format("recorder already stopped".into()))?;
        let part = self.part.clone();
        if let Some(r) = results {
            f.metadata(meta::RESULTS, &meta::results_map(r, self.samples)).map_err(|e| io_err(&part, e))?;
        }
        let file = f.finish().map_err(|e| io_err(&part, e))?;
        if self.durable {
            file.sync_all().map_err(|e| io_err(&part, e))?;
        }
        drop(file);
        std::fs::rename(&part, &self.path).map_err(|e| io_err(&self.path, e))?;
        Ok(std::mem::take(&mut self.path))
    }

    /// Writes one message on channel `slot`, its body appended by `body`.
    #[inline]
    fn put(&mut self, slot: usize, log_time: u64, body: impl FnOnce(&mut Vec<u8>)) {
        let Some(f) = self.file.as_mut() else { return };
        f.message(self.ids[slot], self.seq[slot], log_time, body);
        self.seq[slot] = self.seq[slot].wrapping_add(1);
    }

    /// Remembers the first error and stops writing (the file stays as it is on disk).
    #[cold]
    pub(super) fn fail(&mut self, e: io::Error) {
        if self.error.is_none() {
            self.error = Some(io_err(&self.part, e));
        }
        self.file = None;
    }

    fn write_prediction(&mut self, p: &Sample) {
        self.put(PREDICTION, self.wall_ns(p.t), |b| body::prediction_cdr(b, p));
    }
}

/// Dropped without [`Recorder::finish`] (e.g. the loop panicked): the file is completed with
/// its summary but keeps its `.part` name and has no `results` record. Errors are ignored.
impl Drop for Recorder {
    fn drop(&mut self) {
        if let Some(f) = self.file.take() {
            let _ = f.finish();
        }
    }
}

impl Telemetry for Recorder {
    fn sample(&mut self, smp: &Sample) {
        let i = self.samples as usize;
        self.samples += 1;
        if self.file.is_none() {
            return;
        }
        let ns = self.wall_ns(smp.t);
        self.put(SAMPLE, ns, |b| body::sample_cdr(b, smp));

        if let Some(p) = self.prediction.get(i).copied() {
            self.write_prediction(&p);
        }
        if self.notes.is_some() {
            self.take_notes();
        }

        let full = self.file.as_ref().is_some_and(|f| f.chunk_len() > CHUNK_LIMIT);
        let since = smp.t - self.last_flush_t;
        if full || since >= self.flush_period_s || since.is_nan() {
            self.last_flush_t = smp.t;
            self.flush();
        }
    }

    fn event(&mut self, t: f64, text: &str) {
        Recorder::log(self, t, Level::Info, text);
    }

    fn log(&mut self, t: f64, level: Level, text: &str) {
        Recorder::log(self, t, level, text);
    }
}

/// Creates the file and writes the `run` record, every schema and channel, and flushes them.
fn open(part: &Path, info: &RunInfo) -> io::Result<(McapFile, [u16; SLOTS], u16)> {
    let file = File::create(part)?;
    let library = concat!("hssv-runner/", env!("CARGO_PKG_VERSION"));
    let mut f = McapFile::new(file, library, COMPRESSION, CHUNK_LIMIT + (64 << 10))?;
    let mut ids = [0u16; SLOTS];
    for (slot, def) in CHANNELS.iter().enumerate() {
        let schema = f.add_schema(def.schema, schema::ROS2MSG, schema::ros2msg(def).as_bytes());
        ids[slot] = f.add_channel(schema, def.topic, schema::CDR);
    }
    let log = f.add_schema(schema::LOG_SCHEMA, "jsonschema", schema::LOG_JSON_SCHEMA.as_bytes());
    ids[EVENTS] = f.add_channel(log, schema::EVENTS_TOPIC, "json");
    f.metadata(meta::RUN, &meta::run_map(info))?;
    Ok((f, ids, log))
}

fn io_err(path: &Path, source: io::Error) -> Error {
    Error::Io { path: path.display().to_string(), source }
}
