//! `GET /api/v1/queue`: queued runs in the order they will start, running runs, and the slots.

use crate::App;
use crate::clock::rfc3339;
use axum::Json;
use axum::extract::State;
use serde_json::{Value, json};

pub(super) async fn get(State(app): State<App>) -> Json<Value> {
    let q = app.queue.snapshot();
    let running: Vec<Value> = q
        .running
        .iter()
        .map(|r| json!({"id": r.id, "slot": r.slot, "started_at": rfc3339(r.started_ms), "stopping": r.stopping}))
        .collect();
    Json(json!({
        "queued": q.queued,
        "running": running,
        "slots": {
            "sim": {"limit": q.sim_slots, "busy": q.sim_busy},
            "rig": {"limit": 1, "busy": usize::from(q.rig_busy.is_some()), "run": q.rig_busy},
        },
    }))
}
