//! The MCAP recording of a run (design decision 4 (ARCHITECTURE.md)): one file per run that
//! opens and plots in Foxglove, written incrementally so a crash leaves a file readable up to
//! its last flushed chunk (at most [`FLUSH_PERIOD_S`] of run lost).
//!
//! The file is written as `PATH.part` and renamed to `PATH` by [`Recorder::finish`]. Log
//! time (= publish time) is the run's start on the wall clock plus the sample's time from
//! the start (`Sample::t` in s). Angles are radians inside the runner and degrees only in the
//! recorded `_deg` fields. The wide channels are ROS 2 CDR with `ros2msg` schemas (time as
//! `float64`, quantities as `float32`), the event log JSON (`foxglove.Log`). Chunks (one per
//! second of run) are zstd −3 ([`COMPRESSION`]; LZ4 frames or stored chunks on request).
//!
//! | topic | schema | fields (unit in the name) |
//! |---|---|---|
//! | `/sample` | `hssv_msgs/msg/Sample` | `t_s`, `theta_deg`, `q_deg_s`, `u_m_s`, `w_m_s`; `theta_ref_deg`, `q_ref_deg_s`; `cav_cmd_deg`, `cav_deg`, `fin_cmd_deg`, `fin_deg` (commands after limiting, actual deflections); `cav_n`, `fin_n` (decomposed z-forces rel. trim); `gust_angle_deg`, `gust_amplitude_deg`, `gust_frequency_hz`; `fx_counts` … `tz_counts` (raw, sensor axes), `status` (0 healthy); `saturated`, `gust_on` |
//! | `/prediction` | `hssv_msgs/msg/Prediction` | `t_s`, `theta_deg`, `q_deg_s`, `cav_deg`, `cav_n`, `fin_n` (nonlinear model, sample `i` with the run's sample `i`) |
//! | `/conditions` | `hssv_msgs/msg/Conditions` | `t_s`, `speed_m_s`, `static_pressure_pa`, `water_temp_c`, `cavity_pressure_pa`, `sigma`, `cavity_established`, `ventilated` (the tunnel's measured conditions; only in a run with a conditions source) |
//! | `/events` | `foxglove.Log` (JSON) | `timestamp {sec,nsec}`, `level` (2 info, 3 warning, 4 error), `message`, `name`, `file`, `line` |
//! | `/notes` | `foxglove.Log` (JSON) | as `/events`: the crew's note as `message`, its author as `name`, stamped when written (only in a run noted while it flew) |
//!
//! Metadata records: `run` (scenario, scenario_hash, plan, parameters, seed, backend,
//! controller_id, controller_hash, vehicle, software_version, plus [`RunInfo::extra`]) when
//! the file is opened; `results` (verdict, samples, `metric.NAME`…) when it is finished.
//! The writer is our own (`mcap_file`, checked against the `mcap` crate's strict readers in
//! the tests); reading uses the `mcap` crate. See `docs/recording.md`.

mod body;
mod cdr;
#[doc(hidden)]
pub mod crate_writer;
mod error;
mod json;
mod mcap_file;
mod meta;
mod notes;
mod reader;
mod repair;
mod schema;
mod summary;
mod writer;

#[cfg(test)]
mod tests;

pub use body::{ConditionsMsg, LOG_NAME, conditions_cdr, log_json, prediction_cdr, sample_cdr};
pub use cdr::{ENCAPSULATION, Prim};
pub use error::{Error, Result};
pub use mcap_file::Compression;
pub use meta::{RESULTS, RUN, Results, RunInfo};
pub use notes::{Note, NoteInbox, NoteSender, note_inbox};
pub use reader::{ChannelInfo, Logged, Recording, read, read_bytes};
pub use repair::{PARTIAL, Repaired, partial_path, repair};
pub use schema::{
    CDR, CHANNELS, CONDITIONS, ChannelDef, EVENTS_TOPIC, Field, Kind, LOG_JSON_SCHEMA, LOG_SCHEMA, Level,
    NOTES_TOPIC, PREDICTION, ROS2MSG, SAMPLE, json_schema, ros2msg,
};
pub use summary::{MAX_SUMMARY_BYTES, Summary, summary};
pub use writer::{COMPRESSION, FLUSH_PERIOD_S, Recorder, ZSTD_LEVEL, log_time_ns, part_path};
