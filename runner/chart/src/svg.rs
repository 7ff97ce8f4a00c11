//! Line plots as inline SVG, drawn on the server side: axes with ticks, units and a
//! legend, lines and a shaded band. No scripts, no fonts, nothing fetched.

use crate::text::{escape, num};
use std::fmt::Write;

const W: f64 = 760.0;
const H: f64 = 300.0;
const LEFT: f64 = 62.0;
const RIGHT: f64 = 16.0;
const TOP: f64 = 28.0;
const BOTTOM: f64 = 44.0;

/// One line of a plot.
pub struct Series<'a> {
    pub label: &'a str,
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub color: &'a str,
    /// SVG dash pattern, e.g. "6 4".
    pub dash: Option<&'a str>,
    pub width: f64,
}

/// A shaded band between two curves over the same x.
pub struct Band<'a> {
    pub label: &'a str,
    pub x: &'a [f64],
    pub lo: &'a [f64],
    pub hi: &'a [f64],
    pub color: &'a str,
}

/// Evenly spaced "nice" tick values (1, 2 or 5 × 10^k apart) covering [lo, hi].
pub fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    let span = (hi - lo).abs();
    if !(span.is_finite() && span > 0.0) {
        return vec![lo];
    }
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 1.0, hi + 1.0);
    }
    (lo, hi)
}

/// A plot of `series` over an optional `band`, with `title`, axis labels (with units) and a legend.
pub fn plot(title: &str, x_label: &str, y_label: &str, series: &[Series], band: Option<&Band>) -> String {
    let all_x =
        series.iter().flat_map(|s| s.x.iter().copied()).chain(band.iter().flat_map(|b| b.x.iter().copied()));
    let (x0, x1) = range(all_x);
    let all_y = series
        .iter()
        .flat_map(|s| s.y.iter().copied())
        .chain(band.iter().flat_map(|b| b.lo.iter().chain(b.hi.iter()).copied()));
    let (y0, y1) = range(all_y);
    let pad = 0.06 * (y1 - y0);
    let (y0, y1) = (y0 - pad, y1 + pad);
    let (pw, ph) = (W - LEFT - RIGHT, H - TOP - BOTTOM);
    let px = |x: f64| LEFT + (x - x0) / (x1 - x0) * pw;
    let py = |y: f64| TOP + (y1 - y) / (y1 - y0) * ph;
    let mut s = String::new();
    let _ = write!(
        s,
        "<svg class=\"plot\" viewBox=\"0 0 {W} {H}\" width=\"{W}\" height=\"{H}\" role=\"img\" aria-label=\"{}\">",
        escape(title)
    );
    let _ = write!(s, "<rect x=\"0\" y=\"0\" width=\"{W}\" height=\"{H}\" fill=\"#fff\"/>");
    let _ = write!(
        s,
        "<text x=\"{}\" y=\"18\" text-anchor=\"middle\" font-size=\"13\" font-weight=\"bold\">{}</text>",
        LEFT + pw / 2.0,
        escape(title)
    );
    // Grid and ticks.
    for t in ticks(x0, x1, 8) {
        let x = px(t);
        let _ = write!(
            s,
            "<line x1=\"{x:.1}\" y1=\"{TOP}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#e4e4e4\"/>",
            TOP + ph
        );
        let _ = write!(
            s,
            "<text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-size=\"11\">{}</text>",
            TOP + ph + 15.0,
            num(t)
        );
    }
    for t in ticks(y0, y1, 6) {
        let y = py(t);
        let _ = write!(
            s,
            "<line x1=\"{LEFT}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"#e4e4e4\"/>",
            LEFT + pw
        );
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\" font-size=\"11\">{}</text>",
            LEFT - 6.0,
            y + 4.0,
            num(t)
        );
    }
    let _ = write!(
        s,
        "<rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{pw}\" height=\"{ph}\" fill=\"none\" stroke=\"#444\"/>"
    );
    let _ = write!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-size=\"12\">{}</text>",
        LEFT + pw / 2.0,
        H - 8.0,
        escape(x_label)
    );
    let _ = write!(
        s,
        "<text transform=\"translate(16 {:.1}) rotate(-90)\" text-anchor=\"middle\" font-size=\"12\">{}</text>",
        TOP + ph / 2.0,
        escape(y_label)
    );
    if let Some(b) = band {
        let mut pts = String::new();
        for (x, y) in b.x.iter().zip(b.hi) {
            let _ = write!(pts, "{:.1},{:.1} ", px(*x), py(*y));
        }
        for (x, y) in b.x.iter().zip(b.lo).rev() {
            let _ = write!(pts, "{:.1},{:.1} ", px(*x), py(*y));
        }
        let _ = write!(
            s,
            "<polygon class=\"band\" points=\"{}\" fill=\"{}\" fill-opacity=\"0.25\" stroke=\"none\"/>",
            pts.trim_end(),
            b.color
        );
    }
    for se in series {
        let mut pts = String::new();
        for (x, y) in se.x.iter().zip(se.y).filter(|(x, y)| x.is_finite() && y.is_finite()) {
            let _ = write!(pts, "{:.1},{:.1} ", px(*x), py(*y));
        }
        let dash = se.dash.map(|d| format!(" stroke-dasharray=\"{d}\"")).unwrap_or_default();
        let _ = write!(
            s,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"{}\"{dash}/>",
            pts.trim_end(),
            se.color,
            se.width
        );
    }
    legend(&mut s, series, band, LEFT + pw);
    s.push_str("</svg>");
    s
}

fn legend(s: &mut String, series: &[Series], band: Option<&Band>, right: f64) {
    let rows = series.len() + usize::from(band.is_some());
    let (w, h) = (150.0, 8.0 + 16.0 * rows as f64);
    let (x, mut y) = (right - w - 8.0, TOP + 8.0);
    let _ = write!(
        s,
        "<g class=\"legend\"><rect x=\"{x:.1}\" y=\"{y:.1}\" width=\"{w}\" height=\"{h}\" fill=\"#fff\" fill-opacity=\"0.9\" stroke=\"#999\"/>"
    );
    y += 14.0;
    if let Some(b) = band {
        let _ = write!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"22\" height=\"9\" fill=\"{}\" fill-opacity=\"0.25\"/>",
            x + 8.0,
            y - 8.0,
            b.color
        );
        let _ =
            write!(s, "<text x=\"{:.1}\" y=\"{y:.1}\" font-size=\"11\">{}</text>", x + 36.0, escape(b.label));
        y += 16.0;
    }
    for se in series {
        let dash = se.dash.map(|d| format!(" stroke-dasharray=\"{d}\"")).unwrap_or_default();
        let _ = write!(
            s,
            "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{}\" stroke-width=\"{}\"{dash}/>",
            x + 8.0,
            y - 4.0,
            x + 30.0,
            y - 4.0,
            se.color,
            se.width.max(1.5)
        );
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"{y:.1}\" font-size=\"11\">{}</text>",
            x + 36.0,
            escape(se.label)
        );
        y += 16.0;
    }
    s.push_str("</g>");
}
