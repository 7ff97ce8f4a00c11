//! Pretty JSON that keeps small things on one line — every list (so a θ trace is one
//! line) and every object of a few plain values (`{"value": 16.5, "abs": 3.0, "rel": 0.15}`)
//! — in the structs' field order, so a baseline reads and diffs well.

use model::error::{Result, config_err};
use serde::Serialize;

/// Objects with at most this many plain (non-container) values are written on one line.
const INLINE_FIELDS: usize = 6;

/// A JSON value as serde_json wrote it: scalars as their text, members in order.
enum Node<'a> {
    Plain(&'a str),
    List(Vec<Node<'a>>),
    Map(Vec<(&'a str, Node<'a>)>),
}

/// A reader of compact JSON that serde_json produced (well formed by construction).
struct Reader<'a> {
    s: &'a str,
    i: usize,
}

impl<'a> Reader<'a> {
    fn peek(&self) -> u8 {
        self.s.as_bytes().get(self.i).copied().unwrap_or(b'\0')
    }

    fn string(&mut self) -> &'a str {
        let start = self.i;
        self.i += 1;
        let b = self.s.as_bytes();
        while self.i < b.len() && b[self.i] != b'"' {
            self.i += if b[self.i] == b'\\' { 2 } else { 1 };
        }
        self.i = (self.i + 1).min(b.len());
        &self.s[start..self.i]
    }

    fn node(&mut self) -> Node<'a> {
        match self.peek() {
            b'{' => {
                self.i += 1;
                let mut m = Vec::new();
                while self.peek() != b'}' && self.i < self.s.len() {
                    let k = self.string();
                    self.i += 1; // ':'
                    m.push((k, self.node()));
                    if self.peek() == b',' {
                        self.i += 1;
                    }
                }
                self.i += 1;
                Node::Map(m)
            }
            b'[' => {
                self.i += 1;
                let mut l = Vec::new();
                while self.peek() != b']' && self.i < self.s.len() {
                    l.push(self.node());
                    if self.peek() == b',' {
                        self.i += 1;
                    }
                }
                self.i += 1;
                Node::List(l)
            }
            b'"' => Node::Plain(self.string()),
            _ => {
                let start = self.i;
                while !matches!(self.peek(), b',' | b'}' | b']' | b'\0') {
                    self.i += 1;
                }
                Node::Plain(&self.s[start..self.i])
            }
        }
    }
}

fn inline(n: &Node, out: &mut String) {
    match n {
        Node::Plain(s) => out.push_str(s),
        Node::List(l) => {
            out.push('[');
            for (i, x) in l.iter().enumerate() {
                out.push_str(if i > 0 { ", " } else { "" });
                inline(x, out);
            }
            out.push(']');
        }
        Node::Map(m) => {
            out.push('{');
            for (i, (k, x)) in m.iter().enumerate() {
                out.push_str(if i > 0 { ", " } else { "" });
                out.push_str(k);
                out.push_str(": ");
                inline(x, out);
            }
            out.push('}');
        }
    }
}

fn pretty(n: &Node, depth: usize, out: &mut String) {
    let Node::Map(m) = n else { return inline(n, out) };
    if m.is_empty() || (m.len() <= INLINE_FIELDS && m.iter().all(|(_, x)| matches!(x, Node::Plain(_)))) {
        return inline(n, out);
    }
    out.push('{');
    for (i, (k, x)) in m.iter().enumerate() {
        out.push_str(if i > 0 { ",\n" } else { "\n" });
        out.push_str(&"  ".repeat(depth + 1));
        out.push_str(k);
        out.push_str(": ");
        pretty(x, depth + 1, out);
    }
    out.push('\n');
    out.push_str(&"  ".repeat(depth));
    out.push('}');
}

/// `value` as pretty JSON with small things inline.
pub fn to_string<T: Serialize>(value: &T) -> Result<String> {
    let compact = serde_json::to_string(value).map_err(|e| config_err(format!("cannot write JSON: {e}")))?;
    let tree = Reader { s: &compact, i: 0 }.node();
    let mut out = String::with_capacity(compact.len() * 5 / 4);
    pretty(&tree, 0, &mut out);
    Ok(out)
}
