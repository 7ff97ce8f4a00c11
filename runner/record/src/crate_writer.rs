//! The same recording written with the `mcap` crate's `Writer` instead of [`super::Recorder`]:
//! the same schemas, channels, metadata, CDR bodies (our encoder), chunk boundaries (one per
//! second of run) and zstd level, single-threaded. Only for the writer benchmark
//! (`cargo bench -p runner --bench mcap_writer`), which compares the two on the same work.

use super::body::{prediction_cdr, sample_cdr};
use super::meta::{self, Results, RunInfo};
use super::schema::{self, CHANNELS};
use super::writer::{FLUSH_PERIOD_S, log_time_ns};
use sim::engine::Sample;
use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};

/// Writes `trace` with `prediction` (sample `i` with sample `i`) to `w` through the `mcap`
/// crate, zstd at `level` (the crate takes no negative levels), a chunk per second of run.
pub fn write<W: Write + Seek>(
    w: W,
    info: &RunInfo,
    trace: &[Sample],
    prediction: &[Sample],
    level: u32,
) -> mcap::McapResult<()> {
    let opts = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(level)
        .compression_threads(0)
        // Chunks are closed by time below, as the recorder does; this only bounds their size.
        .chunk_size(Some(1 << 20))
        .library(concat!("hssv-runner/", env!("CARGO_PKG_VERSION")));
    let mut out = opts.create(BufWriter::with_capacity(1 << 16, w))?;
    let mut ids = Vec::new();
    for def in CHANNELS {
        let s = out.add_schema(def.schema, schema::ROS2MSG, schema::ros2msg(&def).as_bytes())?;
        ids.push(out.add_channel(s, def.topic, schema::CDR, &BTreeMap::new())?);
    }
    let log = out.add_schema(schema::LOG_SCHEMA, "jsonschema", schema::LOG_JSON_SCHEMA.as_bytes())?;
    out.add_channel(log, schema::EVENTS_TOPIC, "json", &BTreeMap::new())?;
    let run = meta::run_map(info);
    out.write_metadata(&mcap::records::Metadata { name: meta::RUN.into(), metadata: run })?;
    let mut buf = Vec::with_capacity(1024);
    let mut last_flush = 0.0;
    for (i, smp) in trace.iter().enumerate() {
        let ns = info.start_unix_ns + log_time_ns(smp.t);
        let header = |channel_id, sequence| mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time: ns,
            publish_time: ns,
        };
        buf.clear();
        sample_cdr(&mut buf, smp);
        out.write_to_known_channel(&header(ids[0], i as u32), &buf)?;
        if let Some(p) = prediction.get(i) {
            buf.clear();
            prediction_cdr(&mut buf, p);
            out.write_to_known_channel(&header(ids[1], i as u32), &buf)?;
        }
        if smp.t - last_flush >= FLUSH_PERIOD_S {
            last_flush = smp.t;
            out.flush()?;
        }
    }
    let results = meta::results_map(&Results::default(), trace.len() as u64);
    out.write_metadata(&mcap::records::Metadata { name: meta::RESULTS.into(), metadata: results })?;
    out.finish()?;
    Ok(())
}
