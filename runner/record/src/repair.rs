//! Repair of a recording a crash left without its summary (`NAME.mcap.part`): every record
//! readable up to the first damaged or missing one is copied into a new, complete MCAP file
//! (`NAME.partial.mcap`) with its summary, chunk and metadata indexes rebuilt, so indexed
//! readers open it; a `partial` metadata record says it is not the whole run.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::path::{Path, PathBuf};

use mcap::records::Record;

use super::mcap_file::McapFile;
use super::writer::COMPRESSION;
use crate::{Error, Result};

/// Name of the metadata record that marks a repaired, partial recording.
pub const PARTIAL: &str = "partial";

/// What a repair kept.
#[derive(Clone, Debug, PartialEq)]
pub struct Repaired {
    /// The complete file written.
    pub path: PathBuf,
    /// Messages copied.
    pub messages: u64,
    /// Log time of the last message copied, ns from the run start.
    pub last_log_time_ns: u64,
}

/// `NAME.partial.mcap` for `NAME.mcap.part` (or `NAME.mcap`): where a repair writes.
pub fn partial_path(part: &Path) -> PathBuf {
    let name = part.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stem = name.strip_suffix(".part").unwrap_or(&name);
    let stem = stem.strip_suffix(".mcap").unwrap_or(stem);
    part.with_file_name(format!("{stem}.partial.mcap"))
}

/// One copied record, in file order.
enum Item {
    Schema {
        id: u16,
        name: String,
        encoding: String,
        data: Vec<u8>,
    },
    Channel {
        id: u16,
        schema_id: u16,
        topic: String,
        encoding: String,
    },
    Message {
        channel: u16,
        sequence: u32,
        log_time: u64,
        data: Vec<u8>,
    },
    Metadata {
        name: String,
        map: BTreeMap<String, String>,
    },
    /// The end of a source chunk: the copy closes its chunk here too.
    ChunkEnd,
}

/// Every record readable from `buf`, up to the first damaged or missing one.
fn readable(buf: &[u8]) -> Vec<Item> {
    let mut items = Vec::new();
    let Ok(reader) = crate::reader::file_records(buf) else {
        return items;
    };
    let add = |items: &mut Vec<Item>, r: Record<'_>| match r {
        Record::Schema { header, data } => items.push(Item::Schema {
            id: header.id,
            name: header.name,
            encoding: header.encoding,
            data: data.into_owned(),
        }),
        Record::Channel(c) => items.push(Item::Channel {
            id: c.id,
            schema_id: c.schema_id,
            topic: c.topic,
            encoding: c.message_encoding,
        }),
        Record::Message { header, data } => items.push(Item::Message {
            channel: header.channel_id,
            sequence: header.sequence,
            log_time: header.log_time,
            data: data.into_owned(),
        }),
        Record::Metadata(m) => items.push(Item::Metadata { name: m.name, map: m.metadata }),
        _ => {}
    };
    'records: for record in reader {
        match record {
            Ok(Record::Chunk { header, data }) => {
                let Ok(raw) = crate::reader::chunk_bytes(&header, &data) else { break };
                // A chunk is copied whole or not at all (its CRC covers it whole).
                let mut inside = Vec::new();
                for r in crate::reader::records(&raw) {
                    match r {
                        Ok(r) => add(&mut inside, r),
                        Err(_) => break 'records,
                    }
                }
                items.extend(inside);
                items.push(Item::ChunkEnd);
            }
            Ok(r) => add(&mut items, r),
            Err(_) => break,
        }
    }
    items
}

/// Repairs the recording at `part` into [`partial_path`]: a complete MCAP file holding every
/// readable record, a `partial` metadata record (`reason`, `source`, `messages`) and the
/// rebuilt summary. `reason` says why it ended early. The source file is left as it is.
pub fn repair(part: &Path, reason: &str) -> Result<Repaired> {
    let shown = part.display().to_string();
    let buf = std::fs::read(part).map_err(|source| Error::Io { path: shown.clone(), source })?;
    if !buf.starts_with(mcap::MAGIC) {
        return Err(Error::Format(format!("{shown}: not an MCAP file (no magic)")));
    }
    let items = readable(&buf);
    let out = partial_path(part);
    let tmp = out.with_extension("mcap.tmp");
    let io = |e: std::io::Error| Error::Io { path: tmp.display().to_string(), source: e };
    let file = File::create(&tmp).map_err(io)?;
    let library = concat!("hssv-runner/", env!("CARGO_PKG_VERSION"), " (repaired)");
    let mut f = McapFile::new(file, library, COMPRESSION, 1 << 20).map_err(io)?;
    // Ids are given anew in order; the source's ids map onto them.
    let (mut schema_ids, mut channel_ids) = (HashMap::new(), HashMap::new());
    let (mut messages, mut last) = (0u64, 0u64);
    for item in items {
        match item {
            Item::Schema { id, name, encoding, data } => {
                schema_ids.insert(id, f.add_schema(&name, &encoding, &data));
            }
            Item::Channel { id, schema_id, topic, encoding } => {
                let schema = schema_ids.get(&schema_id).copied().unwrap_or(0);
                channel_ids.insert(id, f.add_channel(schema, &topic, &encoding));
            }
            Item::Message { channel, sequence, log_time, data } => {
                if let Some(&c) = channel_ids.get(&channel) {
                    f.message_bytes(c, sequence, log_time, &data);
                    messages += 1;
                    last = last.max(log_time);
                }
            }
            Item::Metadata { name, map } => f.metadata(&name, &map).map_err(io)?,
            Item::ChunkEnd => f.flush().map_err(io)?,
        }
    }
    let source = part.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mark = BTreeMap::from([
        ("reason".to_string(), reason.to_string()),
        ("source".to_string(), source),
        ("messages".to_string(), messages.to_string()),
        ("last_log_time_ns".to_string(), last.to_string()),
    ]);
    f.metadata(PARTIAL, &mark).map_err(io)?;
    let file = f.finish().map_err(io)?;
    file.sync_all().map_err(io)?;
    drop(file);
    std::fs::rename(&tmp, &out).map_err(io)?;
    Ok(Repaired { path: out, messages, last_log_time_ns: last })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{RunInfo, read};
    use sim::engine::{Sample, Telemetry};

    fn sample(i: usize) -> Sample {
        let mut s = Sample { t: i as f64 * 0.005, ..Sample::default() };
        s.obs.state.theta = (i as f64 * 0.01).sin() * 0.05;
        s
    }

    #[test]
    fn a_crashed_part_becomes_a_complete_indexed_file_marked_partial() {
        let dir = std::env::temp_dir().join(format!("hssv-repair-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.mcap");
        let info = RunInfo { scenario: "crash".into(), ..RunInfo::default() };
        let mut rec = crate::Recorder::new(&path, &info).unwrap().with_flush_period(1e9);
        for i in 0..150 {
            rec.sample(&sample(i));
        }
        rec.event(0.5, "before the flush");
        rec.flush();
        for i in 150..200 {
            rec.sample(&sample(i));
        }
        // What a killed process leaves, plus a torn tail.
        let mut image = std::fs::read(rec.part_path()).unwrap();
        image.extend_from_slice(&[0x05, 0xff, 0x00, 0x13]);
        let part = dir.join("crashed.mcap.part");
        std::fs::write(&part, &image).unwrap();
        drop(rec);

        let r = repair(&part, "the server stopped while it was running").unwrap();
        assert_eq!(r.path, dir.join("crashed.partial.mcap"));
        assert_eq!(r.messages, 150 + 1, "{r:?}");
        let buf = std::fs::read(&r.path).unwrap();
        // An indexed reader opens it: summary, chunk indexes and statistics are there.
        let summary = mcap::Summary::read(&buf).unwrap().expect("a summary");
        assert!(!summary.chunk_indexes.is_empty());
        assert_eq!(summary.stats.unwrap().message_count, 151);
        let back = read(&r.path).unwrap();
        assert!(back.complete);
        assert_eq!(back.topic("/sample").len(), 150);
        assert_eq!(back.metadata["run"]["scenario"], "crash");
        assert_eq!(back.metadata[PARTIAL]["reason"], "the server stopped while it was running");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        let p = std::env::temp_dir().join(format!("hssv-repair-garbage-{}.mcap.part", std::process::id()));
        std::fs::write(&p, b"not an mcap file at all").unwrap();
        assert!(repair(&p, "x").unwrap_err().to_string().contains("not an MCAP file"));
        std::fs::remove_file(&p).unwrap();
    }
}
