//! Hand-written JSON for the hot path: flat objects written straight into the chunk buffer,
//! numbers formatted with integer arithmetic (no serde_json, no allocation per message).

/// Decimal places kept for every float field, in its recorded unit: 1e-4 deg, deg/s, m/s, N,
/// Hz. Digits are what the compressor pays for; this resolution is below what the rig measures.
pub const DECIMALS: u32 = 4;
const SCALE_INT: u64 = 10u64.pow(DECIMALS);
const SCALE: f64 = SCALE_INT as f64;
/// Beyond this |value · 10^DECIMALS| the integer path could round wrongly: shortest round-trip.
const FIXED_LIMIT: f64 = 4.0e15;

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

    /// A float field, rounded to [`DECIMALS`] places; non-finite values are written as null.
    #[inline(always)]
    pub fn f64(&mut self, key: &str, x: f64) {
        self.key(key);
        put_f64(self.buf, x);
    }

    /// An integer field.
    #[inline(always)]
    pub fn int<I: itoa::Integer>(&mut self, key: &str, x: I) {
        self.key(key);
        self.buf.extend_from_slice(itoa::Buffer::new().format(x).as_bytes());
    }

    /// A boolean field.
    #[inline(always)]
    pub fn bool(&mut self, key: &str, x: bool) {
        self.key(key);
        self.buf.extend_from_slice(if x { b"true" } else { b"false" });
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

/// "00" … "99": two digits per lookup.
const PAIRS: &[u8; 200] = b"\
0001020304050607080910111213141516171819\
2021222324252627282930313233343536373839\
4041424344454647484950515253545556575859\
6061626364656667686970717273747576777879\
8081828384858687888990919293949596979899";

/// Appends `x` rounded to [`DECIMALS`] places without trailing zeros (`1.5`, `-0.0123`,
/// `0`), `null` if not finite, and the shortest round-trip form if too large for the fixed path.
#[inline(always)]
pub fn put_f64(buf: &mut Vec<u8>, x: f64) {
    const D: usize = DECIMALS as usize;
    let s = (x * SCALE).abs();
    if s.is_nan() || s >= FIXED_LIMIT {
        put_f64_slow(buf, x);
        return;
    }
    // `s` is finite and below 2^52 here, so the (cheaper) signed conversion is exact.
    let n = (s + 0.5) as i64 as u64;
    if n == 0 {
        buf.push(b'0');
        return;
    }
    let mut tmp = [0u8; 32];
    let mut len = 0;
    if x < 0.0 {
        tmp[0] = b'-';
        len = 1;
    }
    let (int, mut frac) = (n / SCALE_INT, n % SCALE_INT);
    if int < 10 {
        tmp[len] = b'0' + int as u8;
        len += 1;
    } else if int < 100 {
        tmp[len..len + 2].copy_from_slice(pair(int));
        len += 2;
    } else {
        let mut b = itoa::Buffer::new();
        let d = b.format(int).as_bytes();
        tmp[len..len + d.len()].copy_from_slice(d);
        len += d.len();
    }
    if frac != 0 {
        tmp[len] = b'.';
        let first = len + 1;
        let mut at = first + D;
        if D % 2 == 1 {
            at -= 1;
            tmp[at] = b'0' + (frac % 10) as u8;
            frac /= 10;
        }
        while at > first {
            at -= 2;
            tmp[at..at + 2].copy_from_slice(pair(frac % 100));
            frac /= 100;
        }
        let mut trailing = 0;
        let mut f = n % SCALE_INT;
        while f.is_multiple_of(10) {
            f /= 10;
            trailing += 1;
        }
        len = first + D - trailing;
    }
    // A fixed-size copy and a truncate beat a variable-length memcpy call.
    let old = buf.len();
    buf.extend_from_slice(&tmp);
    buf.truncate(old + len);
}

/// The two digits of `v` < 100.
#[inline(always)]
fn pair(v: u64) -> &'static [u8] {
    let i = 2 * v as usize;
    &PAIRS[i..i + 2]
}

#[cold]
fn put_f64_slow(buf: &mut Vec<u8>, x: f64) {
    if x.is_finite() {
        buf.extend_from_slice(zmij::Buffer::new().format_finite(x).as_bytes());
    } else {
        buf.extend_from_slice(b"null");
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

    fn f(x: f64) -> String {
        let mut b = Vec::new();
        put_f64(&mut b, x);
        String::from_utf8(b).unwrap()
    }

    #[test]
    fn floats_are_rounded_to_fixed_decimals_without_trailing_zeros() {
        assert_eq!(DECIMALS, 4, "the cases below are written for 4 decimals");
        assert_eq!(f(0.0), "0");
        assert_eq!(f(-0.0), "0");
        assert_eq!(f(1.5), "1.5");
        assert_eq!(f(-2.0), "-2");
        assert_eq!(f(4.39), "4.39");
        assert_eq!(f(0.0123), "0.0123");
        assert_eq!(f(-0.00012345), "-0.0001");
        assert_eq!(f(0.00004), "0");
        assert_eq!(f(-0.00004), "0");
        assert_eq!(f(57.29577951308232), "57.2958");
        assert_eq!(f(-1234567.89994), "-1234567.8999");
        assert_eq!(f(99.99996), "100");
        assert_eq!(f(123456.00000004), "123456");
        assert_eq!(f(f64::NAN), "null");
        assert_eq!(f(f64::INFINITY), "null");
        assert_eq!(f(f64::NEG_INFINITY), "null");
        assert_eq!(f(1e300).parse::<f64>().unwrap(), 1e300);
        assert_eq!(serde_json::from_str::<f64>(&f(-1e300)).unwrap(), -1e300);
    }

    #[test]
    fn floats_parse_back_within_half_a_unit_of_the_last_place() {
        let half = 0.5 / SCALE;
        let mut x = -12345.6789;
        while x < 12345.0 {
            let s = f(x);
            let back: f64 = s.parse().unwrap();
            assert!((back - x).abs() <= half * (1.0 + 1e-9), "{x} -> {s}");
            x += 0.987654321;
        }
        for x in [1e11, -3.7e11, 4.1e-5, 0.99995, 9.99949999] {
            let back: f64 = f(x).parse().unwrap();
            assert!((back - x).abs() <= half * (1.0 + 1e-9), "{x} -> {}", f(x));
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
        let mut buf = b"xyz".to_vec();
        Json::new(&mut buf).close();
        assert_eq!(buf, b"xyz{}");
        buf.clear();
        let mut j = Json::new(&mut buf);
        j.time(key!("timestamp"), 1_000_000_005);
        j.bool(key!("on"), true);
        j.f64(key!("x_deg"), 0.25);
        j.int(key!("n"), -3i32);
        j.str(key!("s"), "a");
        j.close();
        let v: serde_json::Value = serde_json::from_slice(&buf).unwrap();
        let want = serde_json::json!({"timestamp": {"sec": 1, "nsec": 5}, "on": true, "x_deg": 0.25, "n": -3, "s": "a"});
        assert_eq!(v, want);
    }
}
