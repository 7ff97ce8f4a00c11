//! Hand-written JSON for the hot path: one reused byte buffer, numbers formatted with
//! integer arithmetic (no serde_json, no allocation once the buffer has grown).

/// Decimal places kept for every float field (in its recorded unit: deg, deg/s, m/s, N, Hz).
/// 1e-6 deg is far below any sensor's resolution and keeps messages short and compressible.
pub const DECIMALS: u32 = 6;
const SCALE: f64 = 1e6;
const SCALE_INT: u64 = 1_000_000;
/// Beyond this |value · SCALE| the integer path would lose exactness: use shortest round-trip.
const FIXED_LIMIT: f64 = 9.0e15;

/// The key text `,"NAME":` of a field, built at compile time (the leading comma of the first
/// field becomes the opening brace in [`JsonBuf::end`]).
macro_rules! key {
    ($name:literal) => {
        concat!(",\"", $name, "\":")
    };
}
pub(crate) use key;

/// A flat JSON object under construction in a reused buffer. Keys come from [`key!`].
#[derive(Debug, Default)]
pub struct JsonBuf {
    buf: Vec<u8>,
}

impl JsonBuf {
    /// An empty buffer with room for a typical message.
    pub fn new() -> Self {
        Self { buf: Vec::with_capacity(512) }
    }

    /// Starts a new object, dropping the previous contents (keeps the capacity).
    #[inline]
    pub fn begin(&mut self) {
        self.buf.clear();
    }

    /// Closes the object and returns the message bytes.
    #[inline]
    pub fn end(&mut self) -> &[u8] {
        match self.buf.first_mut() {
            Some(c) => *c = b'{',
            None => self.buf.push(b'{'),
        }
        self.buf.push(b'}');
        &self.buf
    }

    /// A float field, rounded to [`DECIMALS`] places; non-finite values are written as null.
    #[inline]
    pub fn f64(&mut self, key: &str, x: f64) {
        self.buf.extend_from_slice(key.as_bytes());
        put_f64(&mut self.buf, x);
    }

    /// An integer field.
    #[inline]
    pub fn int<I: itoa::Integer>(&mut self, key: &str, x: I) {
        self.buf.extend_from_slice(key.as_bytes());
        self.buf.extend_from_slice(itoa::Buffer::new().format(x).as_bytes());
    }

    /// A boolean field.
    #[inline]
    pub fn bool(&mut self, key: &str, x: bool) {
        self.buf.extend_from_slice(key.as_bytes());
        self.buf.extend_from_slice(if x { b"true" } else { b"false" });
    }

    /// A string field, escaped per RFC 8259.
    pub fn str(&mut self, key: &str, s: &str) {
        self.buf.extend_from_slice(key.as_bytes());
        put_str(&mut self.buf, s);
    }

    /// A Foxglove time field `{"sec":S,"nsec":N}` from nanoseconds.
    pub fn time(&mut self, key: &str, ns: u64) {
        let (sec, nsec) = ((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32);
        self.buf.extend_from_slice(key.as_bytes());
        self.buf.extend_from_slice(b"{\"sec\":");
        self.buf.extend_from_slice(itoa::Buffer::new().format(sec).as_bytes());
        self.buf.extend_from_slice(b",\"nsec\":");
        self.buf.extend_from_slice(itoa::Buffer::new().format(nsec).as_bytes());
        self.buf.push(b'}');
    }
}

/// Appends `x` rounded to [`DECIMALS`] places without trailing zeros (`1.5`, `-0.000123`,
/// `0`), `null` if not finite, and the shortest round-trip form if too large for the fixed path.
#[inline]
pub fn put_f64(buf: &mut Vec<u8>, x: f64) {
    if !x.is_finite() {
        buf.extend_from_slice(b"null");
        return;
    }
    let scaled = (x * SCALE).round();
    if scaled.abs() >= FIXED_LIMIT {
        buf.extend_from_slice(zmij::Buffer::new().format_finite(x).as_bytes());
        return;
    }
    if scaled == 0.0 {
        buf.push(b'0');
        return;
    }
    if scaled < 0.0 {
        buf.push(b'-');
    }
    let n = scaled.abs() as u64;
    let (int, mut frac) = (n / SCALE_INT, n % SCALE_INT);
    buf.extend_from_slice(itoa::Buffer::new().format(int).as_bytes());
    if frac == 0 {
        return;
    }
    let mut width = DECIMALS as usize;
    while frac % 10 == 0 {
        frac /= 10;
        width -= 1;
    }
    let mut digits = [b'0'; DECIMALS as usize];
    for d in digits[..width].iter_mut().rev() {
        *d = b'0' + (frac % 10) as u8;
        frac /= 10;
    }
    buf.push(b'.');
    buf.extend_from_slice(&digits[..width]);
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

    fn f(x: f64) -> String {
        let mut b = Vec::new();
        put_f64(&mut b, x);
        String::from_utf8(b).unwrap()
    }

    #[test]
    fn floats_are_rounded_to_fixed_decimals_without_trailing_zeros() {
        assert_eq!(f(0.0), "0");
        assert_eq!(f(-0.0), "0");
        assert_eq!(f(1.5), "1.5");
        assert_eq!(f(-2.0), "-2");
        assert_eq!(f(4.39), "4.39");
        assert_eq!(f(0.000123), "0.000123");
        assert_eq!(f(-0.0001234567), "-0.000123");
        assert_eq!(f(1e-9), "0");
        assert_eq!(f(-1e-9), "0");
        assert_eq!(f(57.29577951308232), "57.29578");
        assert_eq!(f(123456.0000004), "123456");
        assert_eq!(f(f64::NAN), "null");
        assert_eq!(f(f64::INFINITY), "null");
        assert_eq!(f(f64::NEG_INFINITY), "null");
        assert_eq!(f(1e300).parse::<f64>().unwrap(), 1e300);
        assert_eq!(serde_json::from_str::<f64>(&f(-1e300)).unwrap(), -1e300);
    }

    #[test]
    fn floats_parse_back_within_half_a_unit_of_the_last_place() {
        let mut x = -1234.56789;
        while x < 1234.0 {
            let s = f(x);
            let back: f64 = s.parse().unwrap();
            assert!((back - x).abs() <= 0.5e-6 + 1e-12, "{x} -> {s}");
            x += 0.987654321;
        }
    }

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
        let mut j = JsonBuf::new();
        j.begin();
        assert_eq!(j.end(), b"{}");
        j.begin();
        j.time(key!("timestamp"), 1_000_000_005);
        j.bool(key!("on"), true);
        j.f64(key!("x_deg"), 0.25);
        j.int(key!("n"), -3i32);
        j.str(key!("s"), "a");
        let v: serde_json::Value = serde_json::from_slice(j.end()).unwrap();
        let want = serde_json::json!({"timestamp": {"sec": 1, "nsec": 5}, "on": true, "x_deg": 0.25, "n": -3, "s": "a"});
        assert_eq!(v, want);
    }
}
