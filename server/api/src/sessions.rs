//! Tunnel sessions: opening one, closing it, the crew's notes, and a session as listed.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Longest tunnel name, purpose, crew member or controller name, in characters.
pub const SESSION_FIELD_MAX: usize = 200;
/// Most crew members and allowed controllers.
pub const SESSION_LIST_MAX: usize = 50;
/// Longest note, in characters.
pub const NOTE_MAX: usize = 4000;
/// One line of text: no control characters (the schema's pattern for the session's fields).
pub const ONE_LINE_PATTERN: &str = "^[^\\u0000-\\u001f\\u007f-\\u009f]+$";
/// Lines of text: no control characters but the line feed (a note's pattern).
pub const LINES_PATTERN: &str = "^[^\\u0000-\\u0009\\u000b-\\u001f\\u007f-\\u009f]+$";

/// `POST /api/v1/sessions`: the day's facts. The vehicle is a preset or a stored vehicle
/// (`name` or `name@N`); `controllers` are the controllers the session's runs may fly (empty:
/// any the promotion rules allow).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewSession {
    /// The tunnel's name, one line.
    #[schema(min_length = 1, max_length = 200, pattern = "^[^\\u0000-\\u001f\\u007f-\\u009f]+$")]
    pub tunnel: String,
    /// The vehicle version flown: a preset or a stored vehicle's `name` or `name@N`.
    #[schema(pattern = "^[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}(@[1-9][0-9]{0,8})?$")]
    pub vehicle: String,
    /// The controllers the session's runs may fly (`NAME@VERSION`, a preset, a stored name).
    #[schema(schema_with = session_list)]
    #[serde(default)]
    pub controllers: Vec<String>,
    /// Who is at the tunnel.
    #[schema(schema_with = session_list)]
    #[serde(default)]
    pub crew: Vec<String>,
    /// What the day is for, one line.
    #[schema(min_length = 1, max_length = 200, pattern = "^[^\\u0000-\\u001f\\u007f-\\u009f]+$")]
    pub purpose: String,
    /// The tunnel conditions a rig run of the session needs (docs/model.md §14); none: any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preconditions: Option<Preconditions>,
}

/// A closed range of one measured value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Band {
    pub min: f64,
    pub max: f64,
}

/// The conditions a rig run needs (docs/model.md §14): speed and σ within their bands, the
/// cavity established, all of it for `steady_s`. Before a rig run the gate waits for them up
/// to `wait_s`, then refuses with the figures; leaving them during the run is an event, and
/// aborts it when `abort_outside` says so.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Preconditions {
    /// Tunnel speed band, m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_m_s: Option<Band>,
    /// Cavitation number band.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<Band>,
    /// The cavity must be established.
    #[serde(default)]
    pub cavity_established: bool,
    /// How long the conditions must have held before a run starts, s (default 0).
    #[serde(default)]
    #[schema(minimum = 0, maximum = 3600)]
    pub steady_s: f64,
    /// How long the gate waits for them, s (default 30).
    #[serde(default = "default_wait_s")]
    #[schema(minimum = 0, maximum = 3600)]
    pub wait_s: f64,
    /// Leaving them during a run aborts it (default: an event only).
    #[serde(default)]
    pub abort_outside: bool,
}

fn default_wait_s() -> f64 {
    30.0
}

/// One reading of the tunnel's conditions (docs/model.md §14).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ConditionsReading {
    #[schema(format = DateTime)]
    pub at: String,
    pub speed_m_s: f64,
    pub static_pressure_pa: f64,
    pub water_temp_c: f64,
    pub cavity_pressure_pa: f64,
    pub sigma: f64,
    /// The cavity is established (absent: a reading stored before the cavity's state was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cavity_established: Option<bool>,
    /// Ventilation air is flowing (absent as above).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ventilated: Option<bool>,
}

/// The conditions a rig run started on, which its nonlinear and linear predictions used in
/// place of the vehicle file's speed and σ (docs/model.md §14).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunConditions {
    pub start: ConditionsReading,
    /// The vehicle file's speed, m/s, and σ, which the measured ones replaced.
    pub file_speed_m_s: f64,
    pub file_sigma: f64,
}

/// What a rig agent measured of the tunnel during a run it flew (docs/sessions.md): the reading
/// it started on, the vehicle file's values it replaced, and its readings while it flew (at
/// most one a second, at most `CONDITIONS_SAMPLES_MAX`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MeasuredConditions {
    pub start: MeasuredReading,
    pub file_speed_m_s: f64,
    pub file_sigma: f64,
    #[schema(max_items = 65536)]
    pub samples: Vec<MeasuredReading>,
}

/// One reading in a rig agent's report: a [`ConditionsReading`] stamped, like the rest of the
/// agent protocol, in ms since the epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MeasuredReading {
    /// When it was read, ms since the epoch.
    #[serde(deserialize_with = "crate::int::de")]
    pub at_ms: i64,
    pub speed_m_s: f64,
    pub static_pressure_pa: f64,
    pub water_temp_c: f64,
    pub cavity_pressure_pa: f64,
    pub sigma: f64,
    pub cavity_established: bool,
    pub ventilated: bool,
}

/// Most readings a run's measured conditions carry (one a second: over 18 hours).
pub const CONDITIONS_SAMPLES_MAX: usize = 1 << 16;

/// A session's list (crew, controllers): at most [`SESSION_LIST_MAX`] lines of text.
fn session_list() -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, Type};
    let line = ObjectBuilder::new()
        .schema_type(Type::String)
        .min_length(Some(1))
        .max_length(Some(SESSION_FIELD_MAX))
        .pattern(Some(ONE_LINE_PATTERN));
    ArrayBuilder::new()
        .items(line)
        .max_items(Some(SESSION_LIST_MAX))
        .description(Some("At most 50 entries, each one line of 1 to 200 characters."))
        .build()
}

/// A session: its facts, who opened and closed it and when, and its runs' ids in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Session {
    #[schema(minimum = 1)]
    pub id: i64,
    pub tunnel: String,
    pub vehicle: String,
    pub controllers: Vec<String>,
    pub crew: Vec<String>,
    pub purpose: String,
    pub open: bool,
    pub opened_by: String,
    #[schema(format = DateTime)]
    pub opened_at: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_by: Option<String>,
    #[schema(format = DateTime)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_at: Option<String>,
    /// The tunnel conditions its rig runs need.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preconditions: Option<Preconditions>,
    /// The runs queued while the session was open, oldest first.
    pub runs: Vec<i64>,
    pub notes: i64,
    pub url: String,
}

/// Every session, newest first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionList {
    pub sessions: Vec<Session>,
}

/// `POST /api/v1/sessions/{id}/notes`: what the crew saw, changed or decided.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewNote {
    /// Text (line feeds allowed, no other control characters), 1 to 4000 characters.
    #[schema(
        min_length = 1,
        max_length = 4000,
        pattern = "^[^\\u0000-\\u0009\\u000b-\\u001f\\u007f-\\u009f]+$"
    )]
    pub text: String,
}

/// A note: who wrote it, when, and the run that was running then.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Note {
    #[schema(minimum = 1)]
    pub id: i64,
    #[schema(minimum = 1)]
    pub session_id: i64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_id: Option<i64>,
    pub author: String,
    #[schema(format = DateTime)]
    pub at: String,
    pub text: String,
}

/// A session's notes, oldest first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct NoteList {
    pub notes: Vec<Note>,
}

/// One scenario's runs in a session: how many, and how many passed and failed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionScenarioStats {
    pub scenario: String,
    pub runs: i64,
    pub passed: i64,
    pub failed: i64,
    /// Runs with another outcome (inconclusive, aborted, error, or not finished).
    pub other: i64,
}

/// `GET /api/v1/sessions/{id}/report`: the session's facts, every run in order, the notes, and
/// the day's statistics per scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionReport {
    pub session: Session,
    pub runs: Vec<crate::RunSummary>,
    pub notes: Vec<Note>,
    pub scenarios: Vec<SessionScenarioStats>,
    /// The tunnel's conditions over the day (at most one reading a second, the first
    /// `SESSION_CONDITIONS_MAX`), oldest first.
    #[serde(default)]
    pub conditions: Vec<ConditionsReading>,
    /// Each run's measured conditions against the vehicle file's, in the order of `runs`
    /// (rig runs with a conditions source).
    #[serde(default)]
    pub run_conditions: Vec<SessionRunConditions>,
    /// Each recorded run's pitch angle against its prediction (docs/model.md §11), in the
    /// order of `runs` (the first `SESSION_FIGURES_MAX` runs with a recording).
    #[serde(default)]
    pub figures: Vec<SessionRunFigure>,
}

/// Most runs of a session whose measured and predicted pitch a report carries.
pub const SESSION_FIGURES_MAX: usize = 200;

/// One run's pitch angle as flown against its nonlinear prediction, from its recording,
/// decimated to at most 20 samples a second (degrees; `null` where not finite).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionRunFigure {
    pub run_id: i64,
    pub t_s: Vec<f64>,
    pub theta_ref_deg: Vec<Option<f64>>,
    pub theta_deg: Vec<Option<f64>>,
    /// The prediction at the same times (shorter when the prediction ends first).
    pub predicted_theta_deg: Vec<Option<f64>>,
}

/// Most readings of a session's conditions a report holds (ten hours at one a second).
pub const SESSION_CONDITIONS_MAX: i64 = 36_000;

/// One run's conditions in a session's report, with its model agreement (docs/model.md §12):
/// the measured run against its prediction at the measured conditions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionRunConditions {
    pub run_id: i64,
    pub conditions: RunConditions,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit_theta_pct: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit_q_pct: Option<f64>,
}
