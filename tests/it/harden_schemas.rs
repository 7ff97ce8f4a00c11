//! The schemas of the recorded (and live: the same schemas) channels prove something: every
//! message of a real recording, as the reader returns it, validates against its channel's
//! JSON Schema (the JSON channel's own, or the one the reader's JSON of a CDR channel has,
//! `record::json_schema`) with an independent validator (python `jsonschema`), and an empty
//! message `{}` does not; every CDR message is exactly as long as its `ros2msg` fields.

use std::io::Write;
use std::process::{Command, Stdio};

/// Validates each line `{"topic", "schema", "message"}` of stdin; prints one JSON summary.
const VALIDATE: &str = r#"
import json, sys
import jsonschema
validators, counts, errors = {}, {}, []
for line in sys.stdin:
    d = json.loads(line)
    v = validators.get(d["topic"])
    if v is None:
        cls = jsonschema.validators.validator_for(d["schema"])
        cls.check_schema(d["schema"])
        v = validators[d["topic"]] = cls(d["schema"])
    ok = v.is_valid(d["message"])
    key = d["topic"] + (" {}" if d["message"] == {} else "")
    counts[key] = counts.get(key, 0) + (1 if ok else 0)
    if not ok and d["message"] != {} and len(errors) < 5:
        errors.append([d["topic"], [e.message for e in v.iter_errors(d["message"])][:3]])
print(json.dumps({"valid": counts, "errors": errors}))
"#;

#[test]
fn every_message_of_a_real_recording_validates_against_its_schema_and_an_empty_one_does_not() {
    let python = Command::new("python3").args(["-c", "import jsonschema"]).status();
    if !python.is_ok_and(|s| s.success()) {
        // openapi-spec-validator, which scripts/test-all installs, brings jsonschema.
        crate::support::tool_missing("harden_schemas", "python3 with jsonschema is missing");
        return;
    }
    let dir = std::env::temp_dir().join(format!("hssv-schemas-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let src = dir.join("schemas.rhai");
    // A step, a gust and a trip-free run: samples, predictions and events.
    std::fs::write(
        &src,
        "vehicle(\"tunnel-scale-2015\"); controller(\"reference\"); record_rate(100); settle(0.5); \
         pitch_to(deg(2.0)); hold(1.0); gust_on(2.0, deg(1.0)); hold(1.0); gust_off(); hold(0.5);",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .arg("run")
        .arg(&src)
        .args(["--json", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rec = record::read(v["runs"][0]["artifact"].as_str().unwrap()).unwrap();
    let mut lines = String::new();
    let mut want = std::collections::BTreeMap::new();
    for (topic, ch) in &rec.channels {
        let schema = match (ch.schema_encoding.as_str(), ch.message_encoding.as_str()) {
            ("jsonschema", "json") => ch.schema.clone(),
            ("ros2msg", "cdr") => {
                // The reader refuses a CDR message shorter or longer than its fields; what it
                // returns is the JSON the channel's definition describes.
                let def = record::CHANNELS.iter().find(|d| d.topic == topic).expect("a recorded channel");
                assert_eq!(ch.schema_text, record::ros2msg(def), "{topic}");
                serde_json::from_str(&record::json_schema(def)).unwrap()
            }
            other => panic!("{topic}: unexpected encodings {other:?}"),
        };
        let msgs = rec.topic(topic);
        assert!(!msgs.is_empty(), "{topic} has messages");
        want.insert(topic.clone(), msgs.len());
        for m in msgs.iter().map(|m| &m.value).chain([&serde_json::json!({})]) {
            let line = serde_json::json!({"topic": topic, "schema": schema, "message": m});
            lines.push_str(&line.to_string());
            lines.push('\n');
        }
        let required = schema["required"].as_array().map_or(0, Vec::len);
        assert!(required > 0, "{topic}: the schema requires its fields");
    }
    assert!(want.contains_key("/events"), "the run logged events: {want:?}");
    let mut py = Command::new("python3")
        .args(["-c", VALIDATE])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    py.stdin.take().unwrap().write_all(lines.as_bytes()).unwrap();
    let out = py.wait_with_output().unwrap();
    assert!(out.status.success(), "the validator ran");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["errors"], serde_json::json!([]), "{summary}");
    for (topic, n) in want {
        assert_eq!(summary["valid"][&topic], n, "every {topic} message validates: {summary}");
        assert_eq!(summary["valid"][format!("{topic} {{}}")], 0, "{topic} refuses {{}}: {summary}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
