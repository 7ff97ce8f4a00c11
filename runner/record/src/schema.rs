//! The recorded channels: topic, schema name and fields (name with unit, type, meaning).
//! Each becomes a ROS 2 message definition (`ros2msg`, its messages CDR: `cdr.rs`), which
//! Foxglove decodes natively and offers by field name; the JSON Schema of the same fields
//! describes a message as the reader returns it (`record::read`).

use super::cdr::Prim;
use serde_json::{Map, json};

/// The JSON type of a recorded field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A float; non-finite values are recorded as `null`.
    Number,
    Integer,
    Boolean,
}

/// One field of a channel's messages.
#[derive(Clone, Copy, Debug)]
pub struct Field {
    /// The JSON key, ending in its unit (`theta_deg`, `q_deg_s`, `cav_n`).
    pub name: &'static str,
    pub kind: Kind,
    /// Its ROS 2 type on the wire.
    pub prim: Prim,
    pub description: &'static str,
}

/// One channel: where it is published and what its messages hold.
#[derive(Clone, Copy, Debug)]
pub struct ChannelDef {
    pub topic: &'static str,
    pub schema: &'static str,
    pub description: &'static str,
    pub fields: &'static [Field],
}

/// A measured or computed quantity: `float32`, whose 24-bit mantissa resolves 1e-6 of the
/// unit up to 10 and 1e-4 up to 1,000 (deg, deg/s, m/s, N, Hz), below what the rig measures;
/// half the bytes of a double, which is what the compressor pays for.
const fn num(name: &'static str, description: &'static str) -> Field {
    Field { name, kind: Kind::Number, prim: Prim::Float32, description }
}
/// The time from the run's start: `float64`, exact to the ns over any run.
const fn secs(name: &'static str, description: &'static str) -> Field {
    Field { name, kind: Kind::Number, prim: Prim::Float64, description }
}
const fn int(name: &'static str, description: &'static str) -> Field {
    Field { name, kind: Kind::Integer, prim: Prim::Int32, description }
}
const fn word(name: &'static str, description: &'static str) -> Field {
    Field { name, kind: Kind::Integer, prim: Prim::Uint32, description }
}
const fn flag(name: &'static str, description: &'static str) -> Field {
    Field { name, kind: Kind::Boolean, prim: Prim::Bool, description }
}

/// Everything the loop publishes at a sample time (one `engine::Sample`), in one wide message:
/// a person plots these together, and one wide message is far cheaper than several narrow ones.
/// The flags come last, so no field after them pays CDR alignment padding.
pub const SAMPLE: ChannelDef = ChannelDef {
    topic: "/sample",
    schema: "hssv_msgs/msg/Sample",
    description: "One telemetry sample of the loop: vehicle motion (absolute, body axes), pitch references, surface commands and actual deflections, decomposed surface forces, gust, and the raw transducer record",
    fields: &[
        secs("t_s", "Time from the run's start, s (the log time is the wall clock)"),
        num("theta_deg", "Pitch angle theta, deg"),
        num("q_deg_s", "Pitch rate q, deg/s"),
        num("u_m_s", "Axial velocity u, m/s"),
        num("w_m_s", "Plunge velocity w, m/s"),
        num("theta_ref_deg", "Pitch reference theta_ref, deg"),
        num("q_ref_deg_s", "Outer-loop pitch-rate reference q_ref, deg/s"),
        num("cav_cmd_deg", "Cavitator command (absolute, after limiting), deg"),
        num("cav_deg", "Actual cavitator deflection, deg"),
        num("fin_cmd_deg", "Fin command (absolute, after limiting), deg"),
        num("fin_deg", "Actual fin deflection, deg"),
        num("cav_n", "Cavitator z-force relative to trim, decomposed from the transducer, N"),
        num("fin_n", "Fin z-force relative to trim, decomposed from the transducer, N"),
        num("gust_angle_deg", "Gust flow angle at the fins, deg"),
        num("gust_amplitude_deg", "Gust amplitude A_g, deg"),
        num("gust_frequency_hz", "Gust frequency f_g, Hz"),
        int("fx_counts", "Raw transducer force x (sensor axes, not tared), counts"),
        int("fy_counts", "Raw transducer force y (sensor axes, not tared), counts"),
        int("fz_counts", "Raw transducer force z (sensor axes, not tared), counts"),
        int("tx_counts", "Raw transducer torque x (sensor axes, not tared), counts"),
        int("ty_counts", "Raw transducer torque y (sensor axes, not tared), counts"),
        int("tz_counts", "Raw transducer torque z (sensor axes, not tared), counts"),
        word("status", "Transducer status word; 0 is healthy"),
        flag("saturated", "The controller asked for more than the cavitator limit"),
        flag("gust_on", "Gust generator switched on"),
    ],
};

/// The nonlinear model's prediction at the same sample times.
pub const PREDICTION: ChannelDef = ChannelDef {
    topic: "/prediction",
    schema: "hssv_msgs/msg/Prediction",
    description: "Nonlinear-model prediction of the same run, at the same sample times",
    fields: &[
        secs("t_s", "Time from the run's start, s (the log time is the wall clock)"),
        num("theta_deg", "Predicted pitch angle theta, deg"),
        num("q_deg_s", "Predicted pitch rate q, deg/s"),
        num("cav_deg", "Predicted cavitator deflection, deg"),
        num("cav_n", "Modelled cavitator z-force relative to trim, N"),
        num("fin_n", "Modelled fin z-force relative to trim, N"),
    ],
};

/// The tunnel's measured conditions (docs/model.md §14), a few readings a second, written only
/// when the run had a conditions source (its channel is added with the first reading).
pub const CONDITIONS: ChannelDef = ChannelDef {
    topic: "/conditions",
    schema: "hssv_msgs/msg/Conditions",
    description: "The tunnel's measured conditions: flow speed, static and cavity pressure, water temperature, the cavitation number and the cavity's state",
    fields: &[
        secs("t_s", "Time from the run's start, s (the log time is the wall clock of the reading)"),
        num("speed_m_s", "Flow speed V at the model's station, m/s"),
        num("static_pressure_pa", "Static pressure p_inf at the model's station, Pa"),
        num("water_temp_c", "Water temperature, degC"),
        num("cavity_pressure_pa", "Cavity pressure p_c, Pa"),
        secs("sigma", "Cavitation number sigma = (p_inf - p_c) / (rho V^2 / 2)"),
        flag("cavity_established", "The cavity is established"),
        flag("ventilated", "Ventilation air flows"),
    ],
};

/// Every CDR channel, in channel-id order.
pub const CHANNELS: [ChannelDef; 2] = [SAMPLE, PREDICTION];

/// Topic of the event log.
pub const EVENTS_TOPIC: &str = "/events";
/// Topic of the crew's notes written while the run flew (`foxglove.Log`, like the events).
pub const NOTES_TOPIC: &str = "/notes";
/// The well-known Foxglove log schema name (must be exact).
pub const LOG_SCHEMA: &str = "foxglove.Log";

/// Schema encoding of the wide channels (their message encoding is [`CDR`]).
pub const ROS2MSG: &str = "ros2msg";
/// Message encoding of the wide channels.
pub const CDR: &str = "cdr";

/// The ROS 2 message definition of `def` (its schema record's data): each field's
/// description as a comment above it.
pub fn ros2msg(def: &ChannelDef) -> String {
    let mut s = format!("# {}\n", def.description);
    for f in def.fields {
        s.push_str(&format!("# {}\n{} {}\n", f.description, f.prim.name(), f.name));
    }
    s
}

/// The JSON Schema of `def`'s messages as the reader returns them (non-finite floats `null`).
pub fn json_schema(def: &ChannelDef) -> String {
    let mut props = Map::new();
    for f in def.fields {
        // Non-finite floats are written as `null` (docs/recording.md): the schema says so.
        let ty = match f.kind {
            Kind::Number => json!(["number", "null"]),
            Kind::Integer => json!("integer"),
            Kind::Boolean => json!("boolean"),
        };
        props.insert(f.name.into(), json!({ "type": ty, "description": f.description }));
    }
    // Every field is written in every message (`body.rs`), so each is required: a message
    // that validates is a whole one.
    let required: Vec<&str> = def.fields.iter().map(|f| f.name).collect();
    json!({
        "title": def.schema,
        "description": def.description,
        "type": "object",
        "properties": props,
        "required": required,
    })
    .to_string()
}

/// The JSON Schema of `foxglove.Log`, as Foxglove publishes it (`@foxglove/schemas`): its six
/// fields required, as `body.rs` writes them all.
pub const LOG_JSON_SCHEMA: &str = r#"{"title":"foxglove.Log","description":"A log message","type":"object","required":["timestamp","level","message","name","file","line"],"properties":{"timestamp":{"type":"object","title":"time","required":["sec","nsec"],"properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"description":"Timestamp of log message"},"level":{"title":"foxglove.LogLevel","description":"Log level","oneOf":[{"title":"UNKNOWN","const":0},{"title":"DEBUG","const":1},{"title":"INFO","const":2},{"title":"WARNING","const":3},{"title":"ERROR","const":4},{"title":"FATAL","const":5}]},"message":{"type":"string","description":"Log message"},"name":{"type":"string","description":"Process or node name"},"file":{"type":"string","description":"Filename"},"line":{"type":"integer","minimum":0,"description":"Line number in the file"}}}"#;

pub use sim::level::Level;
