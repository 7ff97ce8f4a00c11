//! The fuzz targets' bodies: each feeds outside input to one parser and checks that it
//! answers (a value or an error naming the problem) without a panic, a hang or an
//! allocation beyond the input's size. Shared by the cargo-fuzz targets (`fuzz/`) and the
//! seed-corpus test of the main test binary (`tests/it/fuzz_seeds.rs`), so CI runs each
//! target over its corpus without cargo-fuzz.

/// One target: it takes any bytes.
pub type Target = fn(&[u8]);

/// Every target by name, as `scripts/fuzz` and the corpus folders (`fuzz/corpus/NAME`) call them.
pub const TARGETS: &[(&str, Target)] = &[
    ("rdt", rdt),
    ("link", link),
    ("api_query", api_query),
    ("cron", cron),
    ("vehicle", vehicle),
    ("controller", controller),
    ("server_config", server_config),
    ("mcap", mcap_reader),
    ("scenario", scenario),
    ("agent_bodies", agent_bodies),
];

fn text(data: &[u8]) -> Option<&str> {
    std::str::from_utf8(data).ok()
}

/// ATI RDT: a request (8 bytes) and a datagram of records; whatever decodes re-encodes to the same bytes.
pub fn rdt(data: &[u8]) {
    if let Ok(r) = rig::rdt::RdtRequest::decode(data) {
        let again = rig::rdt::RdtRequest::decode(&r.encode()).expect("a request re-decodes");
        assert_eq!(again, r);
    }
    if let Ok(records) = rig::rdt::records(data) {
        for r in records {
            assert_eq!(rig::rdt::RdtRecord::decode(&r.encode()), r);
        }
    }
}

/// The flight-computer link: one datagram; whatever decodes re-encodes and decodes the same.
pub fn link(data: &[u8]) {
    if let Ok(p) = rig::link::Packet::decode(data) {
        // Compared as bytes: a decoded float may be NaN, which equals nothing.
        let (mut a, mut b) = ([0u8; rig::link::MAX_PACKET], [0u8; rig::link::MAX_PACKET]);
        let n = p.encode(&mut a);
        let again = rig::link::Packet::decode(&a[..n]).expect("an encoded packet decodes");
        let m = again.encode(&mut b);
        assert_eq!(a[..n], b[..m]);
    }
}

/// The runs list's query string and every time the API parses.
pub fn api_query(data: &[u8]) {
    let Some(q) = text(data) else { return };
    let _ = server::api::check_runs_query(q);
    if let Ok(ms) = server::clock::parse_time(q) {
        // A parsed time prints and parses back to itself (within the ms the API keeps).
        if (-8_000_000_000_000_000..8_000_000_000_000_000).contains(&ms) && !q.trim().starts_with(['+', '-'])
        {
            let shown = server::clock::rfc3339(ms);
            if !shown.starts_with('-') && shown.len() == 24 {
                assert_eq!(server::clock::parse_time(&shown), Ok(ms), "{q:?} → {shown}");
            }
        }
    }
}

/// A schedule's cron expression, and its next time from a few instants.
pub fn cron(data: &[u8]) {
    let Some(t) = text(data) else { return };
    if let Ok(c) = server::cron::Cron::parse(t) {
        for after in [0, 1_800_000_000_000, 4_102_444_800_000] {
            if let Some(next) = c.next_after(after) {
                assert!(next > after);
            }
        }
    }
}

/// A vehicle TOML file, validated as a run would.
pub fn vehicle(data: &[u8]) {
    let Some(t) = text(data) else { return };
    if let Ok(c) = model::vehicle::VehicleConfig::from_toml(t, "fuzz")
        && let Ok(v) = c.build()
        && let Ok(trim) = model::trim::trim(&v, model::trim::TrimMode::Supported)
    {
        let _ = model::linearize::linearize(&v, &trim).modes();
    }
}

/// A controller JSON file.
pub fn controller(data: &[u8]) {
    if let Some(t) = text(data) {
        let _ = model::controller::Controller::from_json(t, "fuzz");
    }
}

/// The server's TOML configuration, resolved as `hssv serve` does.
pub fn server_config(data: &[u8]) {
    if let Some(t) = text(data)
        && let Ok(c) = server::Config::from_toml(t, "fuzz")
    {
        let _ = c.resolved();
    }
}

/// The MCAP reader on any bytes (truncated, corrupt): a recording or an error.
pub fn mcap_reader(data: &[u8]) {
    let _ = record::read_bytes(data, "fuzz.mcap");
}

/// The scenario compiler in its sandbox (no library); the operation budget is smaller than
/// the default so a looping input ends in milliseconds, through the same limit check, and
/// the memory ceiling 64 MB (`scripts/fuzz` stops the target past 512 MB resident).
pub fn scenario(data: &[u8]) {
    if let Some(t) = text(data) {
        let limits = scenario::ScriptLimits {
            max_operations: 20_000,
            max_time: std::time::Duration::from_millis(200),
            max_memory_bytes: 64 * 1024 * 1024,
            ..scenario::ScriptLimits::default()
        };
        let options = scenario::ScenarioOptions { limits, ..scenario::ScenarioOptions::default() };
        let _ = scenario::compile_str(t, "fuzz", &options);
    }
}

/// The agent protocol's bodies: a report batch (parsed and checked as `POST …/report` reads
/// it) and a telemetry upload (JSON lines of one run's frames).
pub fn agent_bodies(data: &[u8]) {
    let _ = server::error::parse_json::<api::agents::ReportRequest>(data);
    if let Ok(frames) = server::agents::telemetry_frames(1, data) {
        assert!(frames.len() <= data.len(), "at most a frame per byte");
    }
}
