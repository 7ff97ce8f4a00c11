//! What the process benchmarks share: a child killed on drop, a fresh folder, a real
//! `hssv serve` on a free port, and a process's memory from `/proc`.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// A child process, killed and reaped when dropped.
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// An empty folder under the temporary directory, named by the bench and `name`.
pub fn fresh(bench: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hssv-bench-{bench}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The `hssv` binary the benchmarks start: this build's, or `HSSV_BENCH_HSSV` (another
/// revision's release binary, to measure two side by side with the same load).
pub fn hssv() -> std::ffi::OsString {
    std::env::var_os("HSSV_BENCH_HSSV").unwrap_or_else(|| env!("CARGO_BIN_EXE_hssv").into())
}

/// Starts `hssv serve --no-auth` on a free port with `config` (and `--database` when given);
/// the process and its URL as printed (`http://127.0.0.1:PORT`).
pub fn serve(dir: &Path, config: &str, database: Option<&str>) -> (Proc, String) {
    std::fs::write(dir.join("hssv.toml"), config).unwrap();
    let mut cmd = Command::new(hssv());
    cmd.args(["serve", "--no-auth", "--bind", "127.0.0.1:0", "--config"])
        .arg(dir.join("hssv.toml"))
        .arg("--data")
        .arg(dir.join("data"))
        .env("RUST_LOG", "warn")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::piped())
        .stderr(Stdio::from(std::fs::File::create(dir.join("serve.log")).unwrap()));
    if let Some(db) = database {
        cmd.args(["--database", db]);
    }
    let mut child = cmd.spawn().expect("start hssv serve");
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let url = line.trim().strip_prefix("listening on ").expect("serve started").to_string();
    std::thread::spawn(move || {
        let mut sink = String::new();
        while out.read_line(&mut sink).map(|n| n > 0).unwrap_or(false) {
            sink.clear();
        }
    });
    (Proc(child), url)
}

/// A field of `/proc/PID/status` in KiB (`VmRSS`, `VmHWM`); 0 when unreadable.
pub fn status_kib(pid: u32, field: &str) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .unwrap_or(0)
}
