//! `GET /api/v1/queue`: queued runs in the order they will start, running runs, and the slots.

use crate::App;
use crate::clock::rfc3339;
use crate::error::Problem;
use crate::queue::Slot;
use api::{QueueView, QueuedEntry, RunningEntry, SlotKind, SlotUse, Slots};
use axum::Json;
use axum::extract::State;

fn kind(s: Slot) -> SlotKind {
    match s {
        Slot::Sim => SlotKind::Sim,
        Slot::Rig => SlotKind::Rig,
    }
}

/// Queued runs in start order, running runs, and the slots.
#[utoipa::path(get, path = "/api/v1/queue", operation_id = "queue_get", tag = "runs", responses((status = 200, description = "queued runs in start order, running runs, slots", body = QueueView), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn get(State(app): State<App>) -> Json<QueueView> {
    let q = app.queue.snapshot();
    Json(QueueView {
        queued: q
            .queued
            .iter()
            .map(|r| QueuedEntry {
                id: r.id,
                priority: r.priority,
                slot: kind(r.slot),
                position: r.position as i64,
            })
            .collect(),
        running: q
            .running
            .iter()
            .map(|r| RunningEntry {
                id: r.id,
                slot: kind(r.slot),
                started_at: rfc3339(r.started_ms),
                stopping: r.stopping,
            })
            .collect(),
        slots: Slots {
            sim: SlotUse { limit: q.sim_slots as i64, busy: q.sim_busy as i64, run: None },
            rig: SlotUse { limit: 1, busy: i64::from(q.rig_busy.is_some()), run: q.rig_busy },
        },
    })
}
