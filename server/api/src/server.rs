//! The server itself: health, the API's closed lists (meta), the queue, the test clock.

use crate::{Backend, Order, Role, RunStatus, SlotKind, SuiteStatus, Verdict};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The server is up: version, schema version, queue size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Health {
    /// `ok`, or `shutting_down` (with 503) once a stop has begun.
    pub status: String,
    pub version: String,
    pub schema_version: i64,
    pub queued: i64,
    pub running: i64,
    pub sim_slots: i64,
}

/// The API's closed lists, so clients (the dashboard) need no copies of them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Meta {
    pub version: String,
    /// Every run status, in life order.
    pub run_statuses: Vec<RunStatus>,
    /// The statuses a run never leaves.
    pub final_run_statuses: Vec<RunStatus>,
    /// Verdicts, lowest severity first.
    pub verdicts: Vec<Verdict>,
    pub backends: Vec<Backend>,
    /// Roles, lowest first.
    pub roles: Vec<Role>,
    pub orders: Vec<Order>,
    pub suite_statuses: Vec<SuiteStatus>,
    /// The largest page size of a list.
    pub page_max: i64,
    /// The metric catalogue (docs/model.md §12): every stored metric's name, words and unit.
    #[serde(default)]
    pub metrics: Vec<MetricDescription>,
}

/// One stored metric as a reader sees it: `largest overshoot` in `%`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MetricDescription {
    /// The stored name (units in the name): `overshoot_pct_max`.
    pub name: String,
    /// In words, without the unit: `largest overshoot`.
    pub label: String,
    /// The unit: `deg`, `%`, `s`, `us`, `ms`, `N`, `dB`, `deg/s`, `count`, `ratio` or `1`.
    pub unit: String,
    /// The unit as printed beside a value (`µs`; empty for a count, a ratio or a fraction).
    pub symbol: String,
    /// A count of things, printed as an integer.
    pub count: bool,
    pub description: String,
}

impl Meta {
    /// The lists of this version of the API (the server adds its metric catalogue).
    pub fn current(version: &str) -> Self {
        Self {
            version: version.to_string(),
            run_statuses: RunStatus::ALL.to_vec(),
            final_run_statuses: RunStatus::FINAL.to_vec(),
            verdicts: Verdict::ALL.to_vec(),
            backends: Backend::ALL.to_vec(),
            roles: Role::ALL.to_vec(),
            orders: Order::ALL.to_vec(),
            suite_statuses: SuiteStatus::ALL.to_vec(),
            page_max: crate::PAGE_MAX,
            metrics: Vec::new(),
        }
    }
}

/// A queued run: its priority and place in the line of its kind of slot (0 starts next).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct QueuedEntry {
    pub id: i64,
    pub priority: i64,
    pub slot: SlotKind,
    pub position: i64,
}

/// A running run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunningEntry {
    pub id: i64,
    pub slot: SlotKind,
    #[schema(format = DateTime)]
    pub started_at: String,
    /// It has been told to stop.
    pub stopping: bool,
}

/// How many slots of a kind there are and how many are busy (`run`: the rig's run).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SlotUse {
    pub limit: i64,
    pub busy: i64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run: Option<i64>,
}

/// Both kinds of slot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Slots {
    pub sim: SlotUse,
    pub rig: SlotUse,
}

/// Queued runs in start order, running runs, and the slots.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct QueueView {
    pub queued: Vec<QueuedEntry>,
    pub running: Vec<RunningEntry>,
    pub slots: Slots,
}

/// The test clock, and the last reading the schedule has acted on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ClockView {
    #[schema(format = DateTime)]
    pub now: String,
    pub now_ms: i64,
    pub schedule_seen_ms: Option<i64>,
}

/// `POST /api/v1/test/clock`: jump to a time, or let time pass.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(untagged)]
pub enum ClockChange {
    Set(SetClock),
    Advance(AdvanceClock),
}

/// Jump to `set`: RFC 3339 text or ms since the epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SetClock {
    pub set: TimeValue,
}

/// A time: ms since the epoch, or text (RFC 3339, a date, or ms).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TimeValue {
    Ms(#[serde(deserialize_with = "crate::int::de")] i64),
    Text(String),
}

impl utoipa::PartialSchema for TimeValue {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, OneOfBuilder, Type};
        let ms = ObjectBuilder::new()
            .schema_type(Type::Integer)
            .minimum(Some(-999_999_999_999_999_f64))
            .maximum(Some(999_999_999_999_999_f64));
        let text = ObjectBuilder::new().schema_type(Type::String).pattern(Some(crate::TIME_PATTERN));
        OneOfBuilder::new().item(ms).item(text).into()
    }
}

impl ToSchema for TimeValue {}

/// Let `advance_s` seconds pass.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AdvanceClock {
    #[schema(minimum = 0, maximum = 1_000_000_000)]
    pub advance_s: f64,
}
