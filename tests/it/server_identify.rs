//! Identification from stored runs on the real server: characterisation runs
//! submitted and run, `POST /api/v1/identify` stores the fitted vehicle as a version, a
//! scenario flies it by name; uploads are versioned; bad requests are JSON problems.

use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{Server, assert_problem, run_id};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(120);

fn library(name: &str) -> String {
    std::fs::read_to_string(format!("{}/scenarios/characterise/{name}.rhai", env!("CARGO_MANIFEST_DIR")))
        .unwrap()
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stored_runs_identify_a_versioned_vehicle_that_scenarios_fly() {
    let s = Server::start("identify");
    let mut ids = Vec::new();
    for name in ["cavitator_sweep", "fin_sweep"] {
        let sub = s.submit(name, &library(name), json!({})).await;
        ids.push(run_id(&sub));
    }
    for id in &ids {
        let run = s.wait_final(*id, WAIT).await;
        assert_eq!(run["status"], "done", "{run}");
    }
    let r = s.post("/api/v1/identify", &json!({"runs": ids, "name": "scale-2015-tunnel-a"})).await;
    assert_eq!(r.status, 201, "{}", r.text());
    let v: Value = r.json().unwrap();
    assert_eq!(
        (v["name"].as_str(), v["version"].as_i64(), v["origin"].as_str()),
        (Some("scale-2015-tunnel-a"), Some(1), Some("identified"))
    );
    let cl = v["identification"]["fin"]["cl_alpha"]["value"].as_f64().unwrap();
    assert!((cl - 3.0).abs() < 0.03, "the preset's lift slope comes back: {cl}");
    assert!(
        v["identification"]["servo"]["omega_rad_s"].as_f64().is_some_and(|w| (w - 35.0).abs() < 1.0),
        "{v}"
    );
    assert!(v["source"].as_str().unwrap().contains("# Identified by hssv identify"));

    // The same identification again is the same version; listed beside the presets.
    let again = s.post("/api/v1/identify", &json!({"runs": ids, "name": "scale-2015-tunnel-a"})).await;
    assert_eq!(again.status, 200, "{}", again.text());
    let list = s.get("/api/v1/vehicles").await.json().unwrap();
    let names: Vec<&str> =
        list["vehicles"].as_array().unwrap().iter().filter_map(|v| v["name"].as_str()).collect();
    assert!(names.contains(&"tunnel-scale-2015") && names.contains(&"scale-2015-tunnel-a"), "{list}");

    // An upload of an edited file under the same name is version 2; @1 is still there.
    let edited = v["source"].as_str().unwrap().replace("rho = 1000.0", "rho = 998.0");
    let up = s
        .client
        .send("POST", "/api/v1/vehicles", Some(("application/toml", edited.clone().into_bytes())))
        .await
        .unwrap();
    assert_eq!(up.status, 201, "{}", up.text());
    assert_eq!(up.json().unwrap()["version"], 2);
    // The same file in JSON (what a generated client sends) is the same version.
    let as_json = s.post("/api/v1/vehicles", &json!({"source": edited})).await;
    assert_eq!(as_json.status, 200, "{}", as_json.text());
    assert_eq!(as_json.json().unwrap()["version"], 2);
    assert_problem(&s.post("/api/v1/vehicles", &json!({"toml": "rho = 1.0"})).await, 400, "invalid_request");
    let one = s.get("/api/v1/vehicles/scale-2015-tunnel-a@1").await.json().unwrap();
    assert_eq!(one["config"]["rho"], 1000.0, "{one}");
    let newest = s.get("/api/v1/vehicles/scale-2015-tunnel-a").await.json().unwrap();
    assert_eq!((newest["version"].as_i64(), newest["config"]["rho"].as_f64()), (Some(2), Some(998.0)));

    // A scenario names it like a preset.
    let src = "vehicle(\"scale-2015-tunnel-a@1\");\nsettle(0.5); pitch_to(deg(2.0)); hold(1.0);";
    let run = s.wait_final(run_id(&s.submit("fly-identified", src, json!({})).await), WAIT).await;
    assert_eq!(
        (run["status"].as_str(), run["vehicle"].as_str()),
        (Some("done"), Some("scale-2015-tunnel-a")),
        "{run}"
    );

    // Bad requests.
    assert_problem(&s.post("/api/v1/identify", &json!({"runs": []})).await, 400, "invalid_request");
    assert_problem(&s.post("/api/v1/identify", &json!({"runs": [99999]})).await, 404, "not_found");
    let bad = s.post("/api/v1/identify", &json!({"runs": [run_id_of(&run)]})).await;
    let p = assert_problem(&bad, 422, "identification_failed");
    assert!(
        p["message"].as_str().unwrap().contains("cavitator fit: too few points"),
        "a closed-loop 2° step is no sweep: {p}"
    );
    let preset_name = VehicleToml::preset_named("tunnel-scale-2015");
    let up = s
        .client
        .send("POST", "/api/v1/vehicles", Some(("application/toml", preset_name.into_bytes())))
        .await
        .unwrap();
    assert_problem(&up, 422, "invalid_vehicle");
    let src = "vehicle(\"no-such-vehicle\");\nhold(1.0);";
    let r = s.post("/api/v1/runs", &json!({"name": "x", "source": src})).await;
    assert_eq!(r.status, 400, "{}", r.text());
}
}

fn run_id_of(run: &Value) -> i64 {
    run["id"].as_i64().unwrap()
}

struct VehicleToml;

impl VehicleToml {
    fn preset_named(name: &str) -> String {
        std::fs::read_to_string(format!(
            "{}/runner/model/presets/vehicles/{name}.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
    }
}
