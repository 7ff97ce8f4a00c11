//! A recording's summary read without its data: the magic at both ends, the footer, and the
//! summary section's schemas, channels and statistics, with every length bounded before it
//! is read. What a server checks of an uploaded file before it calls it a complete recording.

use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use mcap::records::Record;

use crate::mcap_file::MAGIC;
use crate::{Error, Result};

/// Largest summary section read, bytes: ours is a few KiB (schemas, channels, one index
/// entry per second of run); a corrupt footer must not make the reader take what it claims.
pub const MAX_SUMMARY_BYTES: u64 = 64 << 20;

/// The footer record (opcode, length, two offsets, CRC) and the closing magic, bytes.
const TAIL: u64 = 1 + 8 + 20 + 8;

/// What the summary of a complete recording says.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    /// Topic → schema name.
    pub channels: BTreeMap<String, String>,
    /// Messages in the file, from the statistics record (None: the file has none).
    pub message_count: Option<u64>,
}

/// Reads the summary of the MCAP file at `path`: an error naming the file unless it starts
/// and ends with the MCAP magic and its footer points at a summary section that parses and
/// matches its CRC.
pub fn summary(path: impl AsRef<Path>) -> Result<Summary> {
    let path = path.as_ref();
    let shown = path.display().to_string();
    let io = |source| Error::Io { path: shown.clone(), source };
    let bad = |what: String| Error::Format(format!("{shown}: not a complete MCAP recording: {what}"));
    let mut f = std::fs::File::open(path).map_err(io)?;
    let size = f.metadata().map_err(io)?.len();
    if size < MAGIC.len() as u64 + TAIL {
        return Err(bad(format!("{size} bytes is shorter than an MCAP file's magic and footer")));
    }
    let mut head = [0u8; 8];
    f.read_exact(&mut head).map_err(io)?;
    if &head != MAGIC {
        return Err(bad("it does not start with the MCAP magic".into()));
    }
    let mut tail = [0u8; TAIL as usize];
    f.seek(SeekFrom::Start(size - TAIL)).map_err(io)?;
    f.read_exact(&mut tail).map_err(io)?;
    if &tail[TAIL as usize - 8..] != MAGIC {
        return Err(bad("it does not end with the MCAP magic (cut short, or not MCAP)".into()));
    }
    let u64_at = |i: usize| u64::from_le_bytes(tail[i..i + 8].try_into().unwrap_or_default());
    if tail[0] != 0x02 || u64_at(1) != 20 {
        return Err(bad("its last record is not a footer".into()));
    }
    let (start, crc) = (u64_at(9), u32::from_le_bytes(tail[25..29].try_into().unwrap_or_default()));
    let footer_at = size - TAIL;
    if start == 0 {
        return Err(bad("it has no summary section".into()));
    }
    if start < MAGIC.len() as u64 || start > footer_at {
        return Err(bad(format!("its footer points the summary at byte {start} of {size}")));
    }
    let len = footer_at - start;
    if len > MAX_SUMMARY_BYTES {
        return Err(bad(format!(
            "its summary claims {len} bytes, more than the {} MiB a reader accepts",
            MAX_SUMMARY_BYTES >> 20
        )));
    }
    let mut section = vec![0u8; len as usize];
    f.seek(SeekFrom::Start(start)).map_err(io)?;
    f.read_exact(&mut section).map_err(io)?;
    if crc != 0 {
        let mut h = crc32fast::Hasher::new();
        h.update(&section);
        h.update(&tail[..25]);
        if h.finalize() != crc {
            return Err(bad("its summary does not match the footer's CRC".into()));
        }
    }
    let mut schemas = BTreeMap::new();
    let mut topics = Vec::new();
    let mut out = Summary::default();
    for r in crate::reader::records(&section) {
        match r.map_err(|e| bad(format!("its summary: {e}")))? {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => topics.push((c.topic, c.schema_id)),
            Record::Statistics(s) => out.message_count = Some(s.message_count),
            _ => {}
        }
    }
    for (topic, schema) in topics {
        let name = schemas.get(&schema).cloned().ok_or_else(|| {
            bad(format!("channel {topic} names schema {schema}, which the summary does not hold"))
        })?;
        out.channels.insert(topic, name);
    }
    Ok(out)
}
