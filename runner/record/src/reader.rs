//! Reads a recording back for tests and tools: channels with their schemas, every message
//! as a JSON object (CDR messages decoded by their `ros2msg` schema, JSON ones parsed), and
//! the metadata records. A file cut short by a crash reads up to its
//! last complete chunk.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use mcap::records::Record;
use serde_json::Value;

use super::cdr::{self, Prim};
use super::schema::{CDR, ROS2MSG};
use crate::{Error, Result};

/// One channel of a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    pub topic: String,
    /// Schema name, e.g. `hssv.State` or `foxglove.Log`.
    pub schema_name: String,
    /// Schema encoding: `ros2msg` for the CDR channels, `jsonschema` for the JSON ones
    /// (and every channel of older files).
    pub schema_encoding: String,
    /// The schema itself, parsed (`Null` if it was not JSON).
    pub schema: Value,
    /// The schema's text (a `ros2msg` definition; the JSON Schema of a JSON channel).
    pub schema_text: String,
    /// The fields of a CDR channel in wire order, from its `ros2msg` schema (empty for JSON).
    pub fields: Fields,
    pub message_encoding: String,
}

/// One message: its time from the run's start, ns (the file's log time less the run's start
/// on the wall clock; older files count log time from zero), and its body as JSON.
#[derive(Clone, Debug, PartialEq)]
pub struct Logged {
    pub log_time_ns: u64,
    pub value: Value,
}

/// Everything readable from one MCAP file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recording {
    /// The file ends with a footer (the run was finished, or its writer was dropped cleanly).
    pub complete: bool,
    /// Topic → channel.
    pub channels: BTreeMap<String, ChannelInfo>,
    /// Topic → messages in file order.
    pub messages: BTreeMap<String, Vec<Logged>>,
    /// Metadata record name → its map (`run`, `results`).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// The run's start on the wall clock, ns since the Unix epoch (None: an older file whose
    /// log times count from zero).
    pub start_unix_ns: Option<u64>,
}

impl Recording {
    /// The messages of `topic` (empty if there are none).
    pub fn topic(&self, topic: &str) -> &[Logged] {
        self.messages.get(topic).map(Vec::as_slice).unwrap_or(&[])
    }
}

#[derive(Default)]
struct Acc {
    rec: Recording,
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    /// Channel id → topic, and the fields of a CDR channel.
    topics: HashMap<u16, (String, Option<Fields>)>,
}

/// The fields of a CDR channel in wire order.
type Fields = Vec<(String, Prim)>;

/// Reads the recording at `path`. A complete file must be valid throughout; an incomplete one
/// (no footer: the writer died) is read up to the first damaged or missing record.
pub fn read(path: impl AsRef<Path>) -> Result<Recording> {
    let path = path.as_ref();
    let shown = path.display().to_string();
    let buf = std::fs::read(path).map_err(|source| Error::Io { path: shown.clone(), source })?;
    read_bytes(&buf, &shown)
}

/// [`read`] of a recording already in memory; `shown` names it in errors.
pub fn read_bytes(buf: &[u8], shown: &str) -> Result<Recording> {
    let complete = mcap::read::footer(buf).is_ok();
    let bad = |what: String| Error::Format(format!("{shown}: {what}"));
    let reader = file_records(buf).map_err(bad)?;
    let mut acc = Acc { rec: Recording { complete, ..Recording::default() }, ..Acc::default() };
    for record in reader {
        let outcome = match record {
            Ok(Record::Chunk { header, data }) => read_chunk(&mut acc, header, &data),
            Ok(r) => acc.add(r),
            Err(e) => Err(e),
        };
        match outcome {
            Ok(()) => {}
            Err(e) if complete => return Err(bad(e)),
            Err(_) => break,
        }
    }
    let mut rec = acc.rec;
    rec.start_unix_ns = rec
        .metadata
        .get(super::meta::RUN)
        .and_then(|m| m.get(super::meta::START_NS))
        .and_then(|v| v.parse::<u64>().ok())
        .filter(|&ns| ns > 0);
    if let Some(start) = rec.start_unix_ns {
        for m in rec.messages.values_mut().flatten() {
            m.log_time_ns = m.log_time_ns.saturating_sub(start);
        }
    }
    Ok(rec)
}

/// The records of an MCAP file after its magic (an error without it), up to its footer or
/// its end (an incomplete file has no footer); see [`records`].
pub(crate) fn file_records(
    buf: &[u8],
) -> std::result::Result<impl Iterator<Item = std::result::Result<Record<'_>, String>>, String> {
    buf.strip_prefix(mcap::MAGIC)
        .map(records)
        .ok_or_else(|| "not an MCAP file (no magic at its start)".to_string())
}

/// The records of an MCAP byte stream (no magic): each framed here (opcode, length, body)
/// with its length bounded by what is left, then parsed by the `mcap` crate; ends after a
/// footer. Attachments are passed over unread: hssv writes none, and the crate's parser
/// panics on one shorter than its header (a fuzzed 70-byte file).
pub(crate) fn records(mut buf: &[u8]) -> impl Iterator<Item = std::result::Result<Record<'_>, String>> {
    use mcap::records::op;
    std::iter::from_fn(move || {
        loop {
            let (&opcode, rest) = buf.split_first()?;
            let Some((len, rest)) = rest.split_first_chunk::<8>() else {
                buf = &[];
                return Some(Err("a record cut short in its length".into()));
            };
            let len = u64::from_le_bytes(*len);
            if len > rest.len() as u64 {
                buf = &[];
                return Some(Err(format!("a record claims {len} bytes where {} remain", rest.len())));
            }
            let (body, tail) = rest.split_at(len as usize);
            buf = if opcode == op::FOOTER { &[] } else { tail };
            if opcode == op::ATTACHMENT {
                continue;
            }
            return Some(mcap::parse_record(opcode, body).map_err(|e| e.to_string()));
        }
    })
}

/// Largest uncompressed chunk a reader accepts, bytes: the recorder closes its chunks near
/// 1 MiB; a corrupt header must not make the reader reserve what it claims (e.g. 7 EB).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// A chunk's records, decompressed here rather than by `mcap`'s chunk reader, which reserves
/// whatever length a corrupt record inside claims (a fuzzed file asked for 7 EB and aborted
/// the process). The chunk is bounded by [`MAX_CHUNK_BYTES`], must hold exactly the size its
/// header gives and match its CRC; its records are then read with lengths bounded by it.
pub(crate) fn chunk_bytes(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
) -> std::result::Result<Vec<u8>, String> {
    use std::io::Read;
    if header.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(format!(
            "a chunk claims {} uncompressed bytes, more than the {} MiB a reader accepts",
            header.uncompressed_size,
            MAX_CHUNK_BYTES >> 20
        ));
    }
    let size = header.uncompressed_size as usize;
    let raw = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size).map_err(|e| format!("a zstd chunk: {e}"))?,
        "lz4" => {
            let mut out = Vec::with_capacity(size);
            lz4::Decoder::new(data)
                .and_then(|d| d.take(size as u64 + 1).read_to_end(&mut out))
                .map_err(|e| format!("an lz4 chunk: {e}"))?;
            out
        }
        other => return Err(format!("a chunk compressed with '{other}', which this reader does not know")),
    };
    if raw.len() != size {
        return Err(format!("a chunk holds {} bytes where its header says {size}", raw.len()));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&raw) != header.uncompressed_crc {
        return Err("a chunk's CRC does not match its records".into());
    }
    Ok(raw)
}

fn read_chunk(
    acc: &mut Acc,
    header: mcap::records::ChunkHeader,
    data: &[u8],
) -> std::result::Result<(), String> {
    let raw = chunk_bytes(&header, data)?;
    for r in records(&raw) {
        acc.add(r?)?;
    }
    Ok(())
}

impl Acc {
    fn add(&mut self, r: Record<'_>) -> std::result::Result<(), String> {
        match r {
            Record::Schema { header, data } => {
                self.schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Record::Channel(c) => {
                let (name, enc, data) = self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                let text = String::from_utf8_lossy(&data).into_owned();
                let fields = match (c.message_encoding.as_str(), enc.as_str()) {
                    (CDR, ROS2MSG) => {
                        Some(cdr::parse_msg(&text).map_err(|e| format!("channel {}: {e}", c.topic))?)
                    }
                    (CDR, other) => return Err(format!("channel {}: CDR with a '{other}' schema", c.topic)),
                    _ => None,
                };
                self.topics.insert(c.id, (c.topic.clone(), fields.clone()));
                let info = ChannelInfo {
                    topic: c.topic.clone(),
                    schema_name: name,
                    schema_encoding: enc,
                    schema: serde_json::from_slice(&data).unwrap_or(Value::Null),
                    schema_text: text,
                    fields: fields.unwrap_or_default(),
                    message_encoding: c.message_encoding,
                };
                self.rec.messages.entry(c.topic.clone()).or_default();
                self.rec.channels.insert(c.topic, info);
            }
            Record::Message { header, data } => {
                let (topic, fields) = self
                    .topics
                    .get(&header.channel_id)
                    .ok_or_else(|| format!("message on unknown channel {}", header.channel_id))?;
                let value = match fields {
                    Some(f) => cdr::decode(&data, f)
                        .map_err(|e| format!("message {} on {topic} is not its CDR: {e}", header.sequence))?,
                    None => serde_json::from_slice(&data)
                        .map_err(|e| format!("message {} on {topic} is not JSON: {e}", header.sequence))?,
                };
                let list = self.rec.messages.entry(topic.clone()).or_default();
                list.push(Logged { log_time_ns: header.log_time, value });
            }
            Record::Metadata(m) => {
                self.rec.metadata.insert(m.name, m.metadata);
            }
            _ => {}
        }
        Ok(())
    }
}
