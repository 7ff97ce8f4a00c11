//! The recorded channels: topic, schema name and fields (name with unit, JSON type, meaning).
//! Each becomes a JSON Schema of `"type": "object"` so Foxglove offers the fields by name.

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

const fn num(name: &'static str, description: &'static str) -> Field {
    Field { name, kind: Kind::Number, description }
}
const fn int(name: &'static str, description: &'static str) -> Field {
    Field { name, kind: Kind::Integer, description }
}
const fn flag(name: &'static str, description: &'static str) -> Field {
    Field { name, kind: Kind::Boolean, description }
}

/// Motion of the vehicle and the pitch references, one message per sample.
pub const STATE: ChannelDef = ChannelDef {
    topic: "/state",
    schema: "hssv.State",
    description: "Vehicle motion (absolute, body axes) and the pitch references",
    fields: &[
        num("u_m_s", "Axial velocity u, m/s"),
        num("w_m_s", "Plunge velocity w, m/s"),
        num("q_deg_s", "Pitch rate q, deg/s"),
        num("theta_deg", "Pitch angle theta, deg"),
        num("theta_ref_deg", "Pitch reference theta_ref, deg"),
        num("q_ref_deg_s", "Outer-loop pitch-rate reference q_ref, deg/s"),
    ],
};

/// Surface commands, actual deflections and the decomposed surface forces.
pub const SURFACES: ChannelDef = ChannelDef {
    topic: "/surfaces",
    schema: "hssv.Surfaces",
    description: "Surface commands after limiting, actual deflections, and the z-forces decomposed from the transducer (relative to trim)",
    fields: &[
        num("cav_cmd_deg", "Cavitator command (absolute, after limiting), deg"),
        num("fin_cmd_deg", "Fin command (absolute, after limiting), deg"),
        flag("saturated", "The controller asked for more than the cavitator limit"),
        num("cav_deg", "Actual cavitator deflection, deg"),
        num("fin_deg", "Actual fin deflection, deg"),
        num("cav_n", "Cavitator z-force relative to trim, N"),
        num("fin_n", "Fin z-force relative to trim, N"),
    ],
};

/// The raw transducer record and its status word.
pub const TRANSDUCER: ChannelDef = ChannelDef {
    topic: "/transducer",
    schema: "hssv.Transducer",
    description: "Raw 6-axis transducer counts in sensor axes (not tared) and the device status",
    fields: &[
        int("fx_counts", "Force x, counts"),
        int("fy_counts", "Force y, counts"),
        int("fz_counts", "Force z, counts"),
        int("tx_counts", "Torque x, counts"),
        int("ty_counts", "Torque y, counts"),
        int("tz_counts", "Torque z, counts"),
        int("status", "Device status word; 0 is healthy"),
    ],
};

/// The gust generator's setting and the flow angle it produces.
pub const GUST: ChannelDef = ChannelDef {
    topic: "/gust",
    schema: "hssv.Gust",
    description: "Gust generator setting and the gust flow angle at the fins",
    fields: &[
        flag("on", "Gust generator switched on"),
        num("angle_deg", "Gust flow angle at the fins, deg"),
        num("amplitude_deg", "Gust amplitude A_g, deg"),
        num("frequency_hz", "Gust frequency f_g, Hz"),
    ],
};

/// The nonlinear model's prediction at the same sample times.
pub const PREDICTION: ChannelDef = ChannelDef {
    topic: "/prediction",
    schema: "hssv.Prediction",
    description: "Nonlinear-model prediction of the same run, at the same sample times",
    fields: &[
        num("theta_deg", "Predicted pitch angle theta, deg"),
        num("q_deg_s", "Predicted pitch rate q, deg/s"),
        num("cav_deg", "Predicted cavitator deflection, deg"),
        num("cav_n", "Modelled cavitator z-force relative to trim, N"),
        num("fin_n", "Modelled fin z-force relative to trim, N"),
    ],
};

/// Every JSON channel with a generated schema, in channel-id order.
pub const CHANNELS: [ChannelDef; 5] = [STATE, SURFACES, TRANSDUCER, GUST, PREDICTION];

/// Topic of the event log.
pub const EVENTS_TOPIC: &str = "/events";
/// The well-known Foxglove log schema name (must be exact).
pub const LOG_SCHEMA: &str = "foxglove.Log";

/// The JSON Schema of `def`'s messages.
pub fn json_schema(def: &ChannelDef) -> String {
    let mut props = Map::new();
    for f in def.fields {
        let ty = match f.kind {
            Kind::Number => "number",
            Kind::Integer => "integer",
            Kind::Boolean => "boolean",
        };
        props.insert(f.name.into(), json!({ "type": ty, "description": f.description }));
    }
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

/// The JSON Schema of `foxglove.Log`, as Foxglove publishes it.
pub const LOG_JSON_SCHEMA: &str = r#"{"title":"foxglove.Log","description":"A log message","type":"object","properties":{"timestamp":{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"description":"Timestamp of log message"},"level":{"title":"foxglove.LogLevel","description":"Log level","oneOf":[{"title":"UNKNOWN","const":0},{"title":"DEBUG","const":1},{"title":"INFO","const":2},{"title":"WARNING","const":3},{"title":"ERROR","const":4},{"title":"FATAL","const":5}]},"message":{"type":"string","description":"Log message"},"name":{"type":"string","description":"Process or node name"},"file":{"type":"string","description":"Filename"},"line":{"type":"integer","minimum":0,"description":"Line number in the file"}}}"#;

/// Severity of a `foxglove.Log` message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Info = 2,
    Warning = 3,
    Error = 4,
}
