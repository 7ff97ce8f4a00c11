//! A minimal MCAP writer (spec: mcap.dev/spec) built for the hot path: a message's body is
//! written straight into the open chunk's buffer; a flush compresses the chunk in one call
//! (zstd, an LZ4 frame, or stored) and writes it with its message indexes in one `write`. (The `mcap` crate's writer streams
//! every record field through zstd and two CRC layers: ~0.4 µs a message, 3× our budget.)
//! Records here are checked against the `mcap` crate's strict reader in the tests.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, Write};

/// The 8 bytes that open and close every MCAP file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// How chunks are compressed (both are MCAP's well-known compressions, read by Foxglove).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compression {
    /// LZ4 frame format, fastest level: about half zstd's CPU for ~20% larger files.
    Lz4,
    /// zstd at this level (negative: zstd's fast modes).
    Zstd(i32),
    /// Stored as written (MCAP's empty compression name): no compression CPU, files about
    /// 1.7× the zstd ones (docs/performance.md, "Recording: CDR against JSON").
    None,
}

impl Compression {
    fn name(self) -> &'static str {
        match self {
            Self::Lz4 => "lz4",
            Self::Zstd(_) => "zstd",
            Self::None => "",
        }
    }
}

/// Opcode + u64 length.
const RECORD_PREFIX: usize = 9;

struct Schema {
    id: u16,
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct Channel {
    id: u16,
    schema_id: u16,
    topic: String,
    encoding: String,
}

struct ChunkIndex {
    start: u64,
    end: u64,
    offset: u64,
    length: u64,
    index_offsets: Vec<(u16, u64)>,
    index_length: u64,
    compressed: u64,
    uncompressed: u64,
    compression: &'static str,
}

/// An MCAP file being written, data section first; `finish` adds the summary and footer.
pub struct McapFile {
    file: File,
    /// Bytes handed to the file so far (the offset of `out[0]`).
    pos: u64,
    /// Records waiting for the next `write` (outside chunks, or a closed chunk).
    out: Vec<u8>,
    /// CRC of the data section written so far (magic included).
    data_crc: crc32fast::Hasher,
    /// Uncompressed records of the open chunk.
    chunk: Vec<u8>,
    chunk_times: Option<(u64, u64)>,
    /// Per channel id: (log time, offset in `chunk`) of the open chunk's messages.
    index: Vec<Vec<(u64, u64)>>,
    compression: Compression,
    zstd: Option<zstd::bulk::Compressor<'static>>,
    packed: Vec<u8>,
    schemas: Vec<Schema>,
    channels: Vec<Channel>,
    chunks: Vec<ChunkIndex>,
    metadata: Vec<(u64, u64, String)>,
    counts: BTreeMap<u16, u64>,
    times: Option<(u64, u64)>,
}

/// The buffers and compressor a file writes with, kept by the thread between files: a
/// worker's runs reuse them instead of paying fresh pages, a zstd context and the allocator's
/// returns to the OS each run (docs/performance.md, "Recording: CDR against JSON").
#[derive(Default)]
struct Buffers {
    out: Vec<u8>,
    chunk: Vec<u8>,
    packed: Vec<u8>,
    index: Vec<Vec<(u64, u64)>>,
    zstd: Option<zstd::bulk::Compressor<'static>>,
}

/// Largest buffer a thread keeps for its next file, bytes; a larger one (a chunk of large
/// records) is freed with its file.
const MAX_KEPT: usize = 4 << 20;

thread_local! {
    /// The buffers of this thread's last finished file, if any.
    static SPARE: std::cell::RefCell<Option<Buffers>> = const { std::cell::RefCell::new(None) };
}

/// Whether this thread holds spare buffers for its next file.
#[cfg(test)]
pub(crate) fn spare_kept() -> bool {
    SPARE.with(|s| s.borrow().is_some())
}

impl Buffers {
    /// This thread's spare buffers (emptied), or new ones with room for `chunk_capacity`.
    fn take(chunk_capacity: usize) -> Self {
        let mut b = SPARE.with(|s| s.borrow_mut().take()).unwrap_or_default();
        for (v, n) in [
            (&mut b.out, chunk_capacity / 4),
            (&mut b.chunk, chunk_capacity),
            (&mut b.packed, chunk_capacity / 4),
        ] {
            v.clear();
            v.reserve(n);
        }
        b.index.iter_mut().for_each(Vec::clear);
        b
    }

    /// Keeps the buffers for this thread's next file, unless one grew past [`MAX_KEPT`].
    fn keep(self) {
        let sizes = [self.out.capacity(), self.chunk.capacity(), self.packed.capacity()];
        let entries: usize = self.index.iter().map(Vec::capacity).sum();
        if sizes.iter().all(|&n| n <= MAX_KEPT) && entries * 16 <= MAX_KEPT {
            SPARE.with(|s| *s.borrow_mut() = Some(self));
        }
    }
}

impl McapFile {
    /// Starts the file: magic and header, kept in memory until the first flush.
    pub fn new(
        file: File,
        library: &str,
        compression: Compression,
        chunk_capacity: usize,
    ) -> io::Result<Self> {
        let Buffers { out, chunk, packed, index, zstd } = Buffers::take(chunk_capacity);
        let mut f = Self {
            file,
            pos: 0,
            out,
            data_crc: crc32fast::Hasher::new(),
            chunk,
            chunk_times: None,
            index,
            compression: Compression::Lz4,
            zstd,
            packed,
            schemas: Vec::new(),
            channels: Vec::new(),
            chunks: Vec::new(),
            metadata: Vec::new(),
            counts: BTreeMap::new(),
            times: None,
        };
        f.set_compression(compression)?;
        f.out.extend_from_slice(MAGIC);
        let at = begin(&mut f.out, op::HEADER);
        put_str(&mut f.out, "");
        put_str(&mut f.out, library);
        end(&mut f.out, at);
        Ok(f)
    }

    /// Adds a schema (written to the data section, outside chunks) and returns its id.
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> u16 {
        let id = self.schemas.len() as u16 + 1;
        let s = Schema { id, name: name.into(), encoding: encoding.into(), data: data.into() };
        write_schema(&mut self.out, &s);
        self.schemas.push(s);
        id
    }

    /// Adds a channel (written to the data section, outside chunks) and returns its id.
    pub fn add_channel(&mut self, schema_id: u16, topic: &str, encoding: &str) -> u16 {
        let id = self.channels.len() as u16 + 1;
        let c = Channel { id, schema_id, topic: topic.into(), encoding: encoding.into() };
        write_channel(&mut self.out, &c);
        self.channels.push(c);
        if self.index.len() <= id as usize {
            self.index.resize_with(id as usize + 1, Vec::new);
        }
        id
    }

    /// Appends a message to the open chunk, its body appended by `body` straight to the
    /// chunk buffer: no I/O, no allocation once the buffers have grown.
    #[inline]
    pub fn message(&mut self, channel: u16, sequence: u32, log_time: u64, body: impl FnOnce(&mut Vec<u8>)) {
        let at = self.begin_message(channel, sequence, log_time);
        body(&mut self.chunk);
        self.end_message(at, channel, log_time);
    }

    /// Appends a message whose body is already encoded (a repaired file's copy of a
    /// readable message), indexed like [`McapFile::message`].
    pub fn message_bytes(&mut self, channel: u16, sequence: u32, log_time: u64, data: &[u8]) {
        let at = self.begin_message(channel, sequence, log_time);
        self.chunk.extend_from_slice(data);
        self.end_message(at, channel, log_time);
    }

    /// Writes a message record's header into the open chunk; returns where it starts.
    #[inline]
    fn begin_message(&mut self, channel: u16, sequence: u32, log_time: u64) -> usize {
        let at = self.chunk.len();
        // Opcode, length (patched by `end`), channel, sequence, log and publish time: one copy.
        let mut h = [0u8; RECORD_PREFIX + 22];
        h[0] = op::MESSAGE;
        h[9..11].copy_from_slice(&channel.to_le_bytes());
        h[11..15].copy_from_slice(&sequence.to_le_bytes());
        h[15..23].copy_from_slice(&log_time.to_le_bytes());
        h[23..31].copy_from_slice(&log_time.to_le_bytes());
        self.chunk.extend_from_slice(&h);
        at
    }

    /// Closes the message record started at `at`: its length, the index entry, the chunk's times.
    #[inline]
    fn end_message(&mut self, at: usize, channel: u16, log_time: u64) {
        end(&mut self.chunk, at);
        // A reused index may hold slots past this file's channels: only its own are indexed.
        if channel as usize <= self.channels.len()
            && let Some(list) = self.index.get_mut(channel as usize)
        {
            list.push((log_time, at as u64));
        }
        self.chunk_times = Some(widen(self.chunk_times, log_time));
    }

    /// Sets the compression of the chunks closed from now on.
    pub fn set_compression(&mut self, compression: Compression) -> io::Result<()> {
        if let Compression::Zstd(level) = compression {
            match self.zstd.as_mut() {
                Some(z) => z.set_compression_level(level)?,
                None => self.zstd = Some(zstd::bulk::Compressor::new(level)?),
            }
        }
        self.compression = compression;
        Ok(())
    }

    /// Compresses the open chunk into `packed`.
    fn pack(&mut self) -> io::Result<()> {
        self.packed.clear();
        match (self.compression, self.zstd.as_mut()) {
            (Compression::None, _) => {}
            (Compression::Zstd(_), Some(z)) => {
                self.packed.reserve(zstd::zstd_safe::compress_bound(self.chunk.len()));
                z.compress_to_buffer(&self.chunk, &mut self.packed)?;
            }
            _ => {
                // No block or content checksums: the chunk's CRC covers the data (as the mcap
                // crate writes it); the frame's xxHash over it again cost a fifth of the LZ4 time.
                let mut enc = lz4::EncoderBuilder::new()
                    .level(0)
                    .block_checksum(lz4::liblz4::BlockChecksum::NoBlockChecksum)
                    .checksum(lz4::liblz4::ContentChecksum::NoChecksum)
                    .build(std::mem::take(&mut self.packed))?;
                enc.write_all(&self.chunk)?;
                let (packed, done) = enc.finish();
                self.packed = packed;
                done?;
            }
        }
        Ok(())
    }

    /// Uncompressed bytes in the open chunk.
    pub fn chunk_len(&self) -> usize {
        self.chunk.len()
    }

    /// Writes a metadata record (after closing the open chunk) and hands it to the OS.
    pub fn metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> io::Result<()> {
        self.close_chunk()?;
        let offset = self.pos + self.out.len() as u64;
        let at = begin(&mut self.out, op::METADATA);
        put_str(&mut self.out, name);
        put_map(&mut self.out, map);
        end(&mut self.out, at);
        let length = self.pos + self.out.len() as u64 - offset;
        self.metadata.push((offset, length, name.into()));
        self.write_out()
    }

    /// Closes the open chunk and hands everything to the OS: a crash after this loses nothing
    /// written before it.
    pub fn flush(&mut self) -> io::Result<()> {
        self.close_chunk()?;
        self.write_out()
    }

    /// Closes the data section and writes the summary (schemas, channels, statistics, chunk
    /// and metadata indexes, summary offsets) and the footer. Returns the file.
    pub fn finish(mut self) -> io::Result<File> {
        self.close_chunk()?;
        self.write_out()?;
        let crc = std::mem::take(&mut self.data_crc).finalize();
        let at = begin(&mut self.out, op::DATA_END);
        self.out.extend_from_slice(&crc.to_le_bytes());
        end(&mut self.out, at);
        let summary_start = self.pos + self.out.len() as u64;
        let mut s = std::mem::take(&mut self.out);
        let base = s.len();
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        let mut group = |s: &mut Vec<u8>, opcode: u8, from: usize| {
            if s.len() > from {
                groups.push((opcode, summary_start + (from - base) as u64, (s.len() - from) as u64));
            }
        };
        let from = s.len();
        self.schemas.iter().for_each(|x| write_schema(&mut s, x));
        group(&mut s, op::SCHEMA, from);
        let from = s.len();
        self.channels.iter().for_each(|x| write_channel(&mut s, x));
        group(&mut s, op::CHANNEL, from);
        let from = s.len();
        self.write_statistics(&mut s);
        group(&mut s, op::STATISTICS, from);
        let from = s.len();
        self.chunks.iter().for_each(|x| write_chunk_index(&mut s, x));
        group(&mut s, op::CHUNK_INDEX, from);
        let from = s.len();
        for (offset, length, name) in &self.metadata {
            let at = begin(&mut s, op::METADATA_INDEX);
            s.extend_from_slice(&offset.to_le_bytes());
            s.extend_from_slice(&length.to_le_bytes());
            put_str(&mut s, name);
            end(&mut s, at);
        }
        group(&mut s, op::METADATA_INDEX, from);
        let offsets_start = summary_start + (s.len() - base) as u64;
        for (opcode, start, length) in groups {
            let at = begin(&mut s, op::SUMMARY_OFFSET);
            s.push(opcode);
            s.extend_from_slice(&start.to_le_bytes());
            s.extend_from_slice(&length.to_le_bytes());
            end(&mut s, at);
        }
        s.push(op::FOOTER);
        s.extend_from_slice(&20u64.to_le_bytes());
        s.extend_from_slice(&summary_start.to_le_bytes());
        s.extend_from_slice(&offsets_start.to_le_bytes());
        let summary_crc = crc32fast::hash(&s[base..]);
        s.extend_from_slice(&summary_crc.to_le_bytes());
        s.extend_from_slice(MAGIC);
        self.file.write_all(&s)?;
        s.clear();
        Buffers {
            out: s,
            chunk: std::mem::take(&mut self.chunk),
            packed: std::mem::take(&mut self.packed),
            index: std::mem::take(&mut self.index),
            zstd: self.zstd.take(),
        }
        .keep();
        Ok(self.file)
    }

    fn write_statistics(&self, s: &mut Vec<u8>) {
        let (start, end_t) = self.times.unwrap_or((0, 0));
        let at = begin(s, op::STATISTICS);
        s.extend_from_slice(&self.counts.values().sum::<u64>().to_le_bytes());
        s.extend_from_slice(&(self.schemas.len() as u16).to_le_bytes());
        s.extend_from_slice(&(self.channels.len() as u32).to_le_bytes());
        s.extend_from_slice(&0u32.to_le_bytes());
        s.extend_from_slice(&(self.metadata.len() as u32).to_le_bytes());
        s.extend_from_slice(&(self.chunks.len() as u32).to_le_bytes());
        s.extend_from_slice(&start.to_le_bytes());
        s.extend_from_slice(&end_t.to_le_bytes());
        s.extend_from_slice(&((self.counts.len() * 10) as u32).to_le_bytes());
        for (id, n) in &self.counts {
            s.extend_from_slice(&id.to_le_bytes());
            s.extend_from_slice(&n.to_le_bytes());
        }
        end(s, at);
    }

    /// Compresses the open chunk into `out`, followed by its message indexes.
    fn close_chunk(&mut self) -> io::Result<()> {
        let Some((start, end_t)) = self.chunk_times.take() else { return Ok(()) };
        self.pack()?;
        let compression = self.compression.name();
        let offset = self.pos + self.out.len() as u64;
        let o = &mut self.out;
        let at = begin(o, op::CHUNK);
        o.extend_from_slice(&start.to_le_bytes());
        o.extend_from_slice(&end_t.to_le_bytes());
        o.extend_from_slice(&(self.chunk.len() as u64).to_le_bytes());
        o.extend_from_slice(&crc32fast::hash(&self.chunk).to_le_bytes());
        put_str(o, compression);
        let packed = if self.compression == Compression::None { &self.chunk } else { &self.packed };
        let compressed = packed.len() as u64;
        o.extend_from_slice(&compressed.to_le_bytes());
        o.extend_from_slice(packed);
        end(o, at);
        let length = self.pos + o.len() as u64 - offset;
        let mut index_offsets = Vec::new();
        for (id, list) in self.index.iter_mut().enumerate() {
            if list.is_empty() {
                continue;
            }
            let id = id as u16;
            index_offsets.push((id, self.pos + o.len() as u64));
            let at = begin(o, op::MESSAGE_INDEX);
            o.extend_from_slice(&id.to_le_bytes());
            o.extend_from_slice(&((list.len() * 16) as u32).to_le_bytes());
            for (t, off) in list.iter() {
                o.extend_from_slice(&t.to_le_bytes());
                o.extend_from_slice(&off.to_le_bytes());
            }
            end(o, at);
            *self.counts.entry(id).or_insert(0) += list.len() as u64;
            list.clear();
        }
        let index_length = self.pos + o.len() as u64 - offset - length;
        self.chunks.push(ChunkIndex {
            start,
            end: end_t,
            offset,
            length,
            index_offsets,
            index_length,
            compressed,
            uncompressed: self.chunk.len() as u64,
            compression,
        });
        self.times = Some(widen(Some(widen(self.times, start)), end_t));
        self.chunk.clear();
        Ok(())
    }

    /// Writes `out` to the file (unbuffered: one `write` call) and adds it to the data CRC.
    fn write_out(&mut self) -> io::Result<()> {
        if !self.out.is_empty() {
            self.file.write_all(&self.out)?;
            self.data_crc.update(&self.out);
            self.pos += self.out.len() as u64;
            self.out.clear();
        }
        Ok(())
    }
}

#[inline]
fn widen(range: Option<(u64, u64)>, t: u64) -> (u64, u64) {
    match range {
        None => (t, t),
        Some((a, b)) => (a.min(t), b.max(t)),
    }
}

/// Starts a record: opcode and a length to be patched by [`end`]; returns the record's offset.
fn begin(buf: &mut Vec<u8>, opcode: u8) -> usize {
    let at = buf.len();
    buf.push(opcode);
    buf.extend_from_slice(&[0; 8]);
    at
}

fn end(buf: &mut [u8], at: usize) {
    let len = (buf.len() - at - RECORD_PREFIX) as u64;
    buf[at + 1..at + RECORD_PREFIX].copy_from_slice(&len.to_le_bytes());
}

fn put_str(buf: &mut Vec<u8>, s: &str) {
    buf.extend_from_slice(&(s.len() as u32).to_le_bytes());
    buf.extend_from_slice(s.as_bytes());
}

fn put_map(buf: &mut Vec<u8>, map: &BTreeMap<String, String>) {
    let at = buf.len();
    buf.extend_from_slice(&[0; 4]);
    for (k, v) in map {
        put_str(buf, k);
        put_str(buf, v);
    }
    let len = (buf.len() - at - 4) as u32;
    buf[at..at + 4].copy_from_slice(&len.to_le_bytes());
}

fn write_schema(buf: &mut Vec<u8>, s: &Schema) {
    let at = begin(buf, op::SCHEMA);
    buf.extend_from_slice(&s.id.to_le_bytes());
    put_str(buf, &s.name);
    put_str(buf, &s.encoding);
    buf.extend_from_slice(&(s.data.len() as u32).to_le_bytes());
    buf.extend_from_slice(&s.data);
    end(buf, at);
}

fn write_channel(buf: &mut Vec<u8>, c: &Channel) {
    let at = begin(buf, op::CHANNEL);
    buf.extend_from_slice(&c.id.to_le_bytes());
    buf.extend_from_slice(&c.schema_id.to_le_bytes());
    put_str(buf, &c.topic);
    put_str(buf, &c.encoding);
    put_map(buf, &BTreeMap::new());
    end(buf, at);
}

fn write_chunk_index(buf: &mut Vec<u8>, c: &ChunkIndex) {
    let at = begin(buf, op::CHUNK_INDEX);
    buf.extend_from_slice(&c.start.to_le_bytes());
    buf.extend_from_slice(&c.end.to_le_bytes());
    buf.extend_from_slice(&c.offset.to_le_bytes());
    buf.extend_from_slice(&c.length.to_le_bytes());
    buf.extend_from_slice(&((c.index_offsets.len() * 10) as u32).to_le_bytes());
    for (id, off) in &c.index_offsets {
        buf.extend_from_slice(&id.to_le_bytes());
        buf.extend_from_slice(&off.to_le_bytes());
    }
    buf.extend_from_slice(&c.index_length.to_le_bytes());
    put_str(buf, c.compression);
    buf.extend_from_slice(&c.compressed.to_le_bytes());
    buf.extend_from_slice(&c.uncompressed.to_le_bytes());
    end(buf, at);
}
