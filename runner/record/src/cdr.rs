//! ROS 2 CDR (XCDR1, little endian: the encapsulation header `00 01 00 00`), the message
//! encoding of the wide channels (`schema.rs` gives each its `ros2msg` text). Foxglove, ROS 2
//! tools and the MCAP ROS 2 readers decode it natively; a 62 s run's samples are a third of
//! their JSON size and cost no formatting (docs/recording.md, "Channels").
//!
//! Only what the channels use: flat messages of `float64`, `float32`, `int32`, `uint32` and
//! `bool` fields, each aligned to its size from the end of the header.

use serde_json::{Map, Number, Value};

/// The CDR encapsulation header of little-endian plain CDR, as ROS 2 writes it.
pub const ENCAPSULATION: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A ROS 2 primitive type of a recorded field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prim {
    Float64,
    Float32,
    Int32,
    Uint32,
    Bool,
}

impl Prim {
    /// The type's name in a `.msg` definition.
    pub fn name(self) -> &'static str {
        match self {
            Prim::Float64 => "float64",
            Prim::Float32 => "float32",
            Prim::Int32 => "int32",
            Prim::Uint32 => "uint32",
            Prim::Bool => "bool",
        }
    }

    fn of_name(name: &str) -> Option<Self> {
        [Prim::Float64, Prim::Float32, Prim::Int32, Prim::Uint32, Prim::Bool]
            .into_iter()
            .find(|p| p.name() == name)
    }

    fn size(self) -> usize {
        match self {
            Prim::Float64 => 8,
            Prim::Float32 | Prim::Int32 | Prim::Uint32 => 4,
            Prim::Bool => 1,
        }
    }
}

/// Bytes a message is assembled in before it is appended in one copy (a longer one is
/// appended in pieces of this size).
const SCRATCH: usize = 128;

/// A CDR message being appended to a buffer: fields in schema order, each aligned to its size.
/// The fields are assembled in a stack buffer and appended when the message is dropped, so a
/// message of fixed fields is one copy, not a capacity check per field.
pub struct Cdr<'a> {
    buf: &'a mut Vec<u8>,
    scratch: [u8; SCRATCH],
    /// Bytes in `scratch`.
    len: usize,
    /// Bytes of the body so far (after the header): alignment counts from here.
    pos: usize,
}

impl<'a> Cdr<'a> {
    /// Starts a message (its header) at the end of `buf`.
    #[inline]
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        let mut scratch = [0u8; SCRATCH];
        scratch[..4].copy_from_slice(&ENCAPSULATION);
        Self { buf, scratch, len: 4, pos: 0 }
    }

    /// Appends `bytes` after the padding that aligns them to `align`.
    #[inline(always)]
    fn put<const N: usize>(&mut self, align: usize, bytes: [u8; N]) {
        let pad = (align - self.pos % align) % align;
        if self.len + pad + N > SCRATCH {
            self.spill();
        }
        // The scratch holds zeros past `len`: the padding is already there.
        self.len += pad;
        self.pos += pad + N;
        if let Some(dst) = self.scratch.get_mut(self.len..self.len + N) {
            dst.copy_from_slice(&bytes);
        }
        self.len += N;
    }

    /// Appends the assembled bytes to the buffer and empties the scratch.
    #[cold]
    fn spill(&mut self) {
        self.buf.extend_from_slice(&self.scratch[..self.len]);
        self.scratch = [0u8; SCRATCH];
        self.len = 0;
    }

    #[inline(always)]
    pub fn f64(&mut self, x: f64) {
        self.put(8, x.to_le_bytes());
    }

    /// `x` as the nearest `float32` (beyond its range: infinite, read back as not finite).
    #[inline(always)]
    pub fn f32(&mut self, x: f64) {
        self.put(4, (x as f32).to_le_bytes());
    }

    #[inline(always)]
    pub fn i32(&mut self, x: i32) {
        self.put(4, x.to_le_bytes());
    }

    #[inline(always)]
    pub fn u32(&mut self, x: u32) {
        self.put(4, x.to_le_bytes());
    }

    #[inline(always)]
    pub fn bool(&mut self, x: bool) {
        self.put(1, [u8::from(x)]);
    }
}

impl Drop for Cdr<'_> {
    /// The message is complete: its bytes go to the buffer.
    #[inline]
    fn drop(&mut self) {
        self.buf.extend_from_slice(&self.scratch[..self.len]);
    }
}

/// The fields of a flat `ros2msg` definition (`TYPE NAME` lines; `#` comments, blank lines
/// and constants `TYPE NAME=VALUE` skipped), or why it is not one this reader decodes.
pub(crate) fn parse_msg(text: &str) -> Result<Vec<(String, Prim)>, String> {
    let mut fields = Vec::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() || line.contains('=') {
            continue;
        }
        let mut words = line.split_whitespace();
        let (Some(ty), Some(name), None) = (words.next(), words.next(), words.next()) else {
            return Err(format!("the schema line '{line}' is not 'TYPE NAME'"));
        };
        let prim = Prim::of_name(ty).ok_or_else(|| {
            format!("the schema's field '{name}' has type '{ty}', which this reader does not decode")
        })?;
        fields.push((name.to_string(), prim));
    }
    Ok(fields)
}

/// Decodes one message of `fields` into a JSON object (non-finite floats as `null`, as the JSON
/// channels write them); a message shorter or longer than its fields is an error.
pub(crate) fn decode(data: &[u8], fields: &[(String, Prim)]) -> Result<Value, String> {
    let body = match data.split_first_chunk::<4>() {
        Some((&ENCAPSULATION, body)) => body,
        Some((h, _)) => return Err(format!("CDR header {h:02x?} is not little-endian plain CDR")),
        None => return Err("a CDR message shorter than its header".into()),
    };
    let mut at = 0usize;
    let mut out = Map::new();
    for (name, prim) in fields {
        let n = prim.size();
        at = at.div_ceil(n) * n;
        let bytes =
            body.get(at..at + n).ok_or_else(|| format!("the message ends before its field '{name}'"))?;
        at += n;
        let v = match prim {
            Prim::Float64 => {
                let x = f64::from_le_bytes(bytes.try_into().map_err(|_| "float64".to_string())?);
                Number::from_f64(x).map_or(Value::Null, Value::Number)
            }
            Prim::Float32 => {
                let x = f32::from_le_bytes(bytes.try_into().map_err(|_| "float32".to_string())?);
                Number::from_f64(f64::from(x)).map_or(Value::Null, Value::Number)
            }
            Prim::Int32 => {
                Value::from(i32::from_le_bytes(bytes.try_into().map_err(|_| "int32".to_string())?))
            }
            Prim::Uint32 => {
                Value::from(u32::from_le_bytes(bytes.try_into().map_err(|_| "uint32".to_string())?))
            }
            Prim::Bool => match bytes[0] {
                0 => Value::Bool(false),
                1 => Value::Bool(true),
                b => return Err(format!("the bool field '{name}' holds {b}")),
            },
        };
        out.insert(name.clone(), v);
    }
    if at != body.len() {
        return Err(format!("{} bytes after the last field", body.len() - at));
    }
    Ok(Value::Object(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_message_round_trips_with_alignment_and_refuses_a_short_or_long_body() {
        let fields: Vec<(String, Prim)> = [
            ("a", Prim::Bool),
            ("b", Prim::Float64),
            ("c", Prim::Int32),
            ("d", Prim::Uint32),
            ("e", Prim::Float32),
        ]
        .iter()
        .map(|(n, p)| (n.to_string(), *p))
        .collect();
        let mut buf = vec![9u8; 3];
        {
            let mut c = Cdr::new(&mut buf);
            c.bool(true);
            c.f64(f64::NAN);
            c.i32(-5);
            c.u32(u32::MAX);
            c.f32(0.1);
        }
        // Header, bool, 7 bytes of padding, the double, three 4-byte fields.
        assert_eq!(buf.len(), 3 + 4 + 1 + 7 + 8 + 4 + 4 + 4);
        let v = decode(&buf[3..], &fields).unwrap();
        let e = f64::from(0.1f32);
        assert_eq!(v, serde_json::json!({"a": true, "b": null, "c": -5, "d": u32::MAX, "e": e}));
        assert!(decode(&buf[3..buf.len() - 1], &fields).unwrap_err().contains("'e'"));
        let mut long = buf[3..].to_vec();
        long.push(0);
        assert!(decode(&long, &fields).unwrap_err().contains("after the last field"));
        assert!(decode(&[0, 0, 0, 0], &fields).unwrap_err().contains("little-endian"));
    }

    #[test]
    fn a_message_longer_than_the_scratch_is_appended_whole_and_aligned() {
        let mut fields: Vec<(String, Prim)> = vec![("flag".into(), Prim::Bool)];
        fields.extend((0..40).map(|i| (format!("x{i}"), Prim::Float64)));
        let mut buf = Vec::new();
        {
            let mut c = Cdr::new(&mut buf);
            c.bool(false);
            (0..40).for_each(|i| c.f64(f64::from(i) * 0.5));
        }
        assert_eq!(buf.len(), 4 + 8 + 40 * 8);
        let v = decode(&buf, &fields).unwrap();
        assert_eq!(v["flag"], false);
        assert_eq!(v["x39"], 19.5);
    }

    #[test]
    fn a_definition_parses_to_its_fields_and_an_unknown_type_is_named() {
        let f = parse_msg("# comment\nfloat64 x  # trailing\n\nuint8 LEVEL=2\nbool on\n").unwrap();
        assert_eq!(f, vec![("x".to_string(), Prim::Float64), ("on".to_string(), Prim::Bool)]);
        let e = parse_msg("string name\n").unwrap_err();
        assert!(e.contains("'name'") && e.contains("'string'"), "{e}");
    }
}
