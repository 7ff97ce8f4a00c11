//! Hand-written JSON for the event log (`foxglove.Log`): flat objects written straight into
//! the chunk buffer or a live frame, with no serde_json and no allocation per message.

/// The key text `,"NAME":` of a field, built at compile time (the leading comma of the first
/// field becomes the opening brace in [`Json::close`]).
macro_rules! key {
    ($name:literal) => {
        concat!(",\"", $name, "\":")
    };
}
pub(crate) use key;

/// A flat JSON object being appended to a buffer. Keys come from [`key!`]; call
/// [`Json::close`] when done.
pub struct Json<'a> {
    buf: &'a mut Vec<u8>,
    start: usize,
}

impl<'a> Json<'a> {
    /// Starts an object at the end of `buf`.
    #[inline]
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        let start = buf.len();
        Self { buf, start }
    }

    /// Closes the object: the first field's comma becomes `{`, and `}` is appended.
    #[inline]
    pub fn close(self) {
        match self.buf.get_mut(self.start) {
            Some(c) => *c = b'{',
            None => self.buf.push(b'{'),
        }
        self.buf.push(b'}');
    }

    #[inline(always)]
    fn key(&mut self, key: &str) {
        self.buf.extend_from_slice(key.as_bytes());
    }

    /// An integer field.
    #[inline(always)]
    pub fn int<I: itoa::Integer>(&mut self, key: &str, x: I) {
        self.key(key);
        self.buf.extend_from_slice(itoa::Buffer::new().format(x).as_bytes());
    }

    /// A string field, escaped per RFC 8259.
    pub fn str(&mut self, key: &str, s: &str) {
        self.key(key);
        put_str(self.buf, s);
    }

    /// A Foxglove time field `{"sec":S,"nsec":N}` from nanoseconds.
    pub fn time(&mut self, key: &str, ns: u64) {
        let (sec, nsec) = ((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32);
        self.key(key);
        self.buf.extend_from_slice(b"{\"sec\":");
        self.buf.extend_from_slice(itoa::Buffer::new().format(sec).as_bytes());
        self.buf.extend_from_slice(b",\"nsec\":");
        self.buf.extend_from_slice(itoa::Buffer::new().format(nsec).as_bytes());
        self.buf.push(b'}');
    }
}

/// Appends `s` as a JSON string literal.
pub fn put_str(buf: &mut Vec<u8>, s: &str) {
    buf.push(b'"');
    let bytes = s.as_bytes();
    let mut start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        let esc: &[u8] = match b {
            b'"' => b"\\\"",
            b'\\' => b"\\\\",
            b'\n' => b"\\n",
            b'\r' => b"\\r",
            b'\t' => b"\\t",
            0..=0x1f => b"",
            _ => continue,
        };
        buf.extend_from_slice(&bytes[start..i]);
        if esc.is_empty() {
            const HEX: &[u8; 16] = b"0123456789abcdef";
            buf.extend_from_slice(b"\\u00");
            buf.push(HEX[(b >> 4) as usize]);
            buf.push(HEX[(b & 0xf) as usize]);
        } else {
            buf.extend_from_slice(esc);
        }
        start = i + 1;
    }
    buf.extend_from_slice(&bytes[start..]);
    buf.push(b'"');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strings_are_escaped() {
        let mut b = Vec::new();
        put_str(&mut b, "a\"b\\c\nd\u{1}é");
        let s = String::from_utf8(b).unwrap();
        assert_eq!(s, r#""a\"b\\c\nd\u0001é""#);
        let v: serde_json::Value = serde_json::from_str(&s).unwrap();
        assert_eq!(v, "a\"b\\c\nd\u{1}é");
    }

    #[test]
    fn objects_are_flat_with_a_time_field() {
        let mut buf = b"xyz".to_vec();
        Json::new(&mut buf).close();
        assert_eq!(buf, b"xyz{}");
        buf.clear();
        let mut j = Json::new(&mut buf);
        j.time(key!("timestamp"), 1_000_000_005);
        j.int(key!("n"), -3i32);
        j.str(key!("s"), "a");
        j.close();
        let v: serde_json::Value = serde_json::from_slice(&buf).unwrap();
        let want = serde_json::json!({"timestamp": {"sec": 1, "nsec": 5}, "n": -3, "s": "a"});
        assert_eq!(v, want);
    }
}
