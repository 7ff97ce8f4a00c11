//! Vehicles and controllers (presets and stored ones), identification, and the loop analysis as plot data.

use crate::Origin;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::{IntoParams, ToSchema};

/// A vehicle as listed: a preset (`speed_m_s`) or a stored version (`version`, `ref`, `hash`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct VehicleItem {
    pub name: String,
    pub origin: Origin,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_m_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<i64>,
    /// `name@version`.
    #[serde(default, rename = "ref", skip_serializing_if = "Option::is_none")]
    pub reference: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hash: Option<String>,
    #[schema(format = DateTime)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created_at: Option<String>,
    pub url: String,
}

/// Preset and stored vehicles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct VehicleList {
    pub vehicles: Vec<VehicleItem>,
}

/// One vehicle: its configuration, and for a stored one its TOML and provenance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct VehicleDetails {
    #[serde(flatten)]
    pub item: VehicleItem,
    /// The vehicle's parameters as the runner reads them.
    pub config: Value,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// How an identified vehicle was fitted (and from which runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Value>,
}

/// A vehicle file sent as JSON (`POST /api/v1/vehicles` with `application/json`): the same
/// TOML text a `text/plain` upload sends, so typed clients need no second content type.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct VehicleUpload {
    /// The vehicle's TOML file (docs/model.md §3), as `hssv analyze --vehicle FILE` reads it.
    pub source: String,
}

/// A file's bytes (an MCAP recording, an agent's telemetry lines): `type: string, format:
/// binary`, so a generated client hands them over as bytes.
#[derive(Clone, Debug, PartialEq, ToSchema)]
#[schema(value_type = String, format = Binary)]
pub struct BinaryFile(pub Vec<u8>);

/// A text document in a response (CSV, the Prometheus exposition, an HTML report): `type: string`.
#[derive(Clone, Debug, PartialEq, ToSchema)]
#[schema(value_type = String)]
pub struct TextFile(pub String);

/// A stored vehicle version (`created`: it is new); an identified one carries its fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct VehicleStored {
    #[serde(flatten)]
    pub item: VehicleItem,
    pub created: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identification: Option<Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
}

/// `POST /api/v1/identify`: the runs to fit from, the base vehicle and the stored name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct IdentifyRequest {
    /// Run ids with a complete recording, each once (1 to 100).
    #[schema(schema_with = distinct_run_ids)]
    pub runs: Vec<RunId>,
    /// A preset or stored vehicle as the base (default: what the first run flew).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle: Option<String>,
    /// The stored name (default: the base's name + `-identified`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

/// 1 to 100 distinct run ids.
fn distinct_run_ids() -> utoipa::openapi::schema::Array {
    utoipa::openapi::schema::ArrayBuilder::new()
        .items(crate::id_schema())
        .min_items(Some(1))
        .max_items(Some(100))
        .unique_items(true)
        .description(Some("Run ids with a complete recording, each once (1 to 100)."))
        .build()
}

/// A run id (≥ 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct RunId(#[serde(deserialize_with = "crate::int::de")] pub i64);

impl utoipa::PartialSchema for RunId {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        crate::id_schema().into()
    }
}

impl ToSchema for RunId {}

/// A controller as listed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ControllerItem {
    /// The name to ask for it by (a preset's key, or an upload's name).
    pub name: String,
    /// The controller's own name, as run records and analysis titles show it.
    #[serde(default)]
    pub display_name: String,
    /// Content hash of its dynamics.
    pub hash: String,
    pub description: Option<String>,
    pub origin: Origin,
    #[schema(format = DateTime)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created_at: Option<String>,
    pub url: String,
}

/// Preset and uploaded controllers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ControllerList {
    pub controllers: Vec<ControllerItem>,
}

/// A controller with its loop analysis on `analysis_vehicle` (or why there is none).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ControllerDetails {
    #[serde(flatten)]
    pub item: ControllerItem,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_time_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outer_kp: Option<f64>,
    /// An uploaded controller's file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<Value>,
    pub analysis_vehicle: String,
    /// Margins and loop shape numbers (`null` when the analysis failed).
    pub analysis: Option<Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub analysis_error: Option<String>,
    /// An upload's answer: whether it is new.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created: Option<bool>,
    /// An upload named like a preset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// `GET /api/v1/controllers/{id}`: the vehicle preset of the loop analysis.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct AnalysisVehicleQuery {
    /// A vehicle preset (default: the default vehicle).
    pub vehicle: Option<String>,
}

/// `GET /api/v1/controllers/{id}/analysis`: the vehicle and how many points to plot.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct AnalysisQuery {
    /// A vehicle preset (default: the default vehicle).
    pub vehicle: Option<String>,
    /// Plotted frequencies (default 600).
    #[param(minimum = 2, maximum = 4000)]
    pub points: Option<i64>,
}

/// One loop's curves against frequency.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LoopCurves {
    pub magnitude: Vec<f64>,
    pub phase_deg: Vec<f64>,
    /// |S|.
    pub sensitivity: Vec<f64>,
    /// |T|.
    pub complementary: Vec<f64>,
}

/// A bound on a loop shape, drawn as a line from `from_hz` to `to_hz`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SpecLine {
    pub name: String,
    /// `sensitivity` or `complementary`.
    pub curve: String,
    pub max: f64,
    pub from_hz: Option<f64>,
    pub to_hz: f64,
}

/// The loop analysis as plot data: |S| and |T| of the pitch-rate (inner) and pitch (outer)
/// loops against frequency, the bounds as lines, and the full report with the margins.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LoopPlot {
    pub controller: String,
    pub controller_hash: String,
    pub vehicle: String,
    pub freq_hz: Vec<f64>,
    pub inner: LoopCurves,
    pub outer: LoopCurves,
    pub spec: Vec<SpecLine>,
    pub report: Value,
}

/// `POST /api/v1/controllers`: a controller file (the format of
/// `runner/model/presets/controllers/*.json`); the server checks its dynamics (422
/// `invalid_controller` when they are not a valid controller) and stores it by content hash.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ControllerFile {
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The inner loop's sample time, s.
    pub sample_time_s: f64,
    /// The outer loop's proportional gain, q_ref = outer_kp · (θ_ref − θ).
    pub outer_kp: f64,
    /// The inner loop's discrete state space: matrices `A`, `B`, `C`, `D`.
    pub inner: Value,
    /// Margins the design expects (checked by the analysis), by name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expected: Option<Value>,
}
