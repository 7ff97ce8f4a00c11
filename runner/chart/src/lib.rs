//! The building blocks of the self-contained report pages (the regression suite's and the
//! identification's): inline SVG line plots, the page's style sheet, number formatting and
//! XML escaping. No scripts, no fonts, nothing fetched.

pub mod svg;
pub mod text;

/// The git commit of the build (`-dirty` with uncommitted changes), or "unknown"; embedded
/// by `build.rs` (reports and `/metrics` print it).
pub const GIT_COMMIT: &str = env!("HSSV_GIT_COMMIT");

pub const STYLE: &str = "body{font-family:system-ui,-apple-system,'Segoe UI',Helvetica,Arial,sans-serif;margin:24px;color:#222;max-width:1100px}\
table{border-collapse:collapse;margin:8px 0 16px}th,td{border:1px solid #ccc;padding:3px 8px;text-align:left;font-size:13px;vertical-align:top}\
th{background:#f2f2f2}td.n{text-align:right;font-variant-numeric:tabular-nums}\
.v{font-weight:bold;padding:1px 6px;border-radius:3px;color:#fff}.pass{background:#2e7d32}.fail{background:#c62828}.error{background:#6a1b9a}\
section{border-top:1px solid #ddd;margin-top:18px;padding-top:6px}li{font-size:13px;margin:2px 0}.bad{color:#c62828;font-weight:bold}\
svg.plot{display:block;border:1px solid #ddd;margin:8px 0;max-width:100%;height:auto;font-family:sans-serif}";
