//! Shared by the rig tests and `hssv bench realtime`-like checks: the real `hssv rig-emulator`
//! process on free ports, with `--log-commands`, its stdout lines collected.

use rig::RigConfig;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The watchdogs of the tests and their deadline monitor's lateness limit, ms, relaxed from
/// the defaults (50 ms watchdogs, `max_late_ms` 20) that a rig computer must hold
/// (docs/rig-protocol.md §4): this 2-vCPU VM, shared with other builds, sometimes freezes as
/// a whole for 50–60 ms, which would trip a default limit before the injected fault does and
/// make a fault test pass or fail on the machine's load. Every fault under test is permanent
/// or longer (the loss burst is 300 ms), so 200 ms still catches each one. What the defaults
/// themselves do is tested with [`Emulator::rig_at_defaults`], and how often this machine
/// trips at them is `hssv bench realtime --runs N` (`rig_bench`).
pub const TEST_WATCHDOG_MS: u64 = 200;

/// Consecutive overruns the tests allow: a VM freeze of 200 ms is caught up in about as many steps.
pub const TEST_OVERRUNS_IN_ROW: u64 = 400;

/// A short rig plan: the gust comes on at 0.5 s, a pitch step at 1 s; 5 s in all.
pub const PLAN: &str = r#"backend("rig"); record_rate(200.0); settle(0.5); gust_on(0.5, deg(1.0)); hold(0.5);
pitch_to(deg(2.0)); hold(4.0);"#;

/// The emulator process with its stdout lines (`--log-commands`); killed when dropped.
pub struct Emulator {
    child: Child,
    pub rdt_port: u16,
    pub link_port: u16,
    /// The configuration page's port (`netftapi2.xml`).
    pub http_port: u16,
    /// The tunnel conditions' Modbus/TCP port, when asked for (`--conditions-port`).
    pub conditions_port: Option<u16>,
    pub lines: Arc<Mutex<Vec<String>>>,
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Fault times (`--…-after-s`) count from the stream's first start, which comes before the
/// tare and the delay probe: about 1.5 s before the run's t = 0.
pub fn emulator(faults: &[&str]) -> Emulator {
    spawn(&["--rdt-port", "0", "--link-port", "0"], faults)
}

/// An emulator on given ports (a rig restarted in place).
pub fn emulator_on(rdt_port: u16, link_port: u16, http_port: u16, faults: &[&str]) -> Emulator {
    let (r, l, h) = (rdt_port.to_string(), link_port.to_string(), http_port.to_string());
    spawn(&["--rdt-port", &r, "--link-port", &l, "--http-port", &h], faults)
}

fn spawn(ports: &[&str], faults: &[&str]) -> Emulator {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["rig-emulator", "--log-commands"])
        .args(ports)
        // Ended by itself if a test leaks it; a longer life when the faults ask for one.
        .args(if faults.contains(&"--exit-after-s") { &[][..] } else { &["--exit-after-s", "60"][..] })
        .args(faults)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("hssv runs");
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    out.read_line(&mut first).unwrap();
    let port = |key: &str| -> u16 {
        first
            .split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .unwrap_or_else(|| panic!("{first}"))
            .parse()
            .unwrap()
    };
    let (rdt_port, link_port, http_port) = (port("rdt_port="), port("link_port="), port("http_port="));
    let conditions_port = first.contains("conditions_port=").then(|| port("conditions_port="));
    let lines = Arc::new(Mutex::new(Vec::new()));
    let keep = lines.clone();
    std::thread::spawn(move || {
        let mut l = String::new();
        while out.read_line(&mut l).map(|n| n > 0).unwrap_or(false) {
            keep.lock().unwrap().push(l.trim().to_string());
            l.clear();
        }
    });
    Emulator { child, rdt_port, link_port, http_port, conditions_port, lines }
}

impl Emulator {
    pub fn rig(&self) -> RigConfig {
        let mut c = RigConfig::at("127.0.0.1", self.rdt_port, self.link_port);
        c.transducer.http_port = self.http_port;
        c.limits.watchdog_ms = TEST_WATCHDOG_MS;
        c.limits.link_watchdog_ms = TEST_WATCHDOG_MS;
        c.limits.max_late_ms = TEST_WATCHDOG_MS as f64;
        c.limits.max_overruns_in_row = TEST_OVERRUNS_IN_ROW;
        c
    }

    /// This emulator as a rig flies it: every limit at its default (the relaxed [`Self::rig`]
    /// is for the fault tests), the local ports free.
    pub fn rig_at_defaults(&self) -> RigConfig {
        let mut c = RigConfig::at("127.0.0.1", self.rdt_port, self.link_port);
        c.transducer.http_port = self.http_port;
        c
    }

    pub fn lines(&self) -> Vec<String> {
        self.lines.lock().unwrap().clone()
    }

    /// Waits (with a deadline) until the emulator's last servo line is neutral and its last
    /// gust line is off; returns the lines. Fails with them otherwise.
    pub fn wait_safe(&self) -> Vec<String> {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let lines = self.lines();
            // The rig's own watchdog neutralising (latched) counts as much as a neutral command.
            let last = |what: &str| {
                lines
                    .iter()
                    .rev()
                    .find(|l| l.starts_with(what) || l.starts_with("watchdog neutral=1"))
                    .cloned()
            };
            let servo_neutral = last("servo ").is_some_and(|l| l.contains("neutral=1"));
            let gust_off = last("gust ").is_none_or(|l| l.contains("on=0") || l.starts_with("watchdog"));
            if servo_neutral && gust_off {
                return lines;
            }
            assert!(
                Instant::now() < deadline,
                "the surfaces were not commanded to neutral / gust off: {lines:#?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits until some line satisfies `f` (deadline `within`).
    pub fn wait_line(&self, within: Duration, f: impl Fn(&str) -> bool) -> String {
        let deadline = Instant::now() + within;
        loop {
            if let Some(l) = self.lines().into_iter().find(|l| f(l)) {
                return l;
            }
            assert!(
                Instant::now() < deadline,
                "no such emulator line within {within:?}: {:#?}",
                self.lines()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The `[rig]` section of a server configuration for this emulator.
    pub fn server_config(&self) -> Vec<String> {
        vec![
            "[rig.transducer]".into(),
            "host = \"127.0.0.1\"".into(),
            format!("port = {}", self.rdt_port),
            // Free local ports: several test servers run at once (the rig lock still holds).
            "bind = \"127.0.0.1:0\"".into(),
            format!("http_port = {}", self.http_port),
            "[rig.link]".into(),
            "host = \"127.0.0.1\"".into(),
            format!("port = {}", self.link_port),
            "bind = \"127.0.0.1:0\"".into(),
            "[rig.limits]".into(),
            format!("watchdog_ms = {TEST_WATCHDOG_MS}"),
            format!("link_watchdog_ms = {TEST_WATCHDOG_MS}"),
            format!("max_late_ms = {TEST_WATCHDOG_MS}.0"),
            format!("max_overruns_in_row = {TEST_OVERRUNS_IN_ROW}"),
        ]
    }
}

/// The number after `prefix` in `text` (e.g. "delay " in "… delay 61.0 ms …").
pub fn number_after(text: &str, prefix: &str) -> f64 {
    text.split(prefix)
        .nth(1)
        .and_then(|r| r.split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-')).next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no number after {prefix:?} in {text}"))
}
