//! The emulator's HTTP interface, as the Net F/T box serves it: `/netftapi2.xml` (the
//! configuration page of `rig::netft_http`, with the live status word, latch and bias) and a
//! small index page. One thread, non-blocking accept polled with a stop flag, one request
//! per connection with short timeouts: a client that stalls delays only itself.

use crate::netft_http::{CAL_PAGE, ConfigPage, PAGE, escape};
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU32, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

/// How long one connection may take to send its request and read the answer.
const CLIENT_TIMEOUT: Duration = Duration::from_secs(2);
/// Largest request head read, bytes.
const MAX_REQUEST: usize = 8 << 10;
/// How often the accept loop looks at the stop flag.
const POLL: Duration = Duration::from_millis(10);

/// What the page shows that changes while the emulator runs; written by the emulator's
/// loop with plain atomic stores (no lock, no allocation on its thread).
#[derive(Debug, Default)]
pub struct LiveState {
    pub status: AtomicU32,
    pub latched: AtomicBool,
    pub bias: [AtomicI32; 6],
}

/// The HTTP thread; stops and joins when dropped.
pub struct HttpServer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for HttpServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Serves `page` (with `live`'s values filled in) on `listener` until the returned server is dropped.
pub fn spawn(listener: TcpListener, page: ConfigPage, live: Arc<LiveState>) -> std::io::Result<HttpServer> {
    listener.set_nonblocking(true)?;
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let page = Mutex::new(page);
    let thread = std::thread::Builder::new().name("rig-emulator-http".into()).spawn(move || {
        while !s.load(Ordering::Relaxed) {
            match listener.accept() {
                Ok((conn, _)) => {
                    let mut p = page.lock().unwrap_or_else(PoisonError::into_inner);
                    p.status = live.status.load(Ordering::Relaxed);
                    p.latched = live.latched.load(Ordering::Relaxed);
                    p.bias = std::array::from_fn(|i| live.bias[i].load(Ordering::Relaxed));
                    let _ = answer(conn, &p);
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(POLL),
                Err(_) => std::thread::sleep(POLL),
            }
        }
    })?;
    Ok(HttpServer { stop, thread: Some(thread) })
}

/// Reads one request head and answers it: the page, the index, 404 or 405.
fn answer(mut conn: TcpStream, page: &ConfigPage) -> std::io::Result<()> {
    conn.set_nonblocking(false)?;
    conn.set_read_timeout(Some(CLIENT_TIMEOUT))?;
    conn.set_write_timeout(Some(CLIENT_TIMEOUT))?;
    let mut head = Vec::with_capacity(512);
    let mut buf = [0u8; 512];
    while !head.windows(4).any(|w| w == b"\r\n\r\n") && head.len() < MAX_REQUEST {
        let n = conn.read(&mut buf)?;
        if n == 0 {
            break;
        }
        head.extend_from_slice(&buf[..n]);
    }
    let text = String::from_utf8_lossy(&head);
    let mut words = text.lines().next().unwrap_or("").split_whitespace();
    let (method, target) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
    // `?index=N` (a configuration slot) is accepted; the emulator has one configuration.
    let path = target.split('?').next().unwrap_or("");
    let (status, kind, body) = match (method, path) {
        ("GET" | "HEAD", PAGE) => ("200 OK", "text/xml", page.render()),
        ("GET" | "HEAD", CAL_PAGE) => ("200 OK", "text/xml", page.render_calibration()),
        ("GET" | "HEAD", "/" | "/index.htm" | "/index.html") => ("200 OK", "text/html", index(page)),
        ("GET" | "HEAD", _) => ("404 Not Found", "text/plain", format!("no page {path}\n")),
        _ => ("405 Method Not Allowed", "text/plain", format!("method {method} not allowed\n")),
    };
    let mut out = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    )
    .into_bytes();
    if method != "HEAD" {
        out.extend_from_slice(body.as_bytes());
    }
    conn.write_all(&out)?;
    conn.flush()
}

fn index(page: &ConfigPage) -> String {
    format!(
        "<!doctype html><title>{p}</title><h1>{p} (hssv rig-emulator)</h1>\
         <p>Calibration #{c} {sn}: {cpf} counts/{fu}, {cpt} counts/{tu}; RDT {rate} Hz.</p>\
         <p><a href=\"{PAGE}\">{PAGE}</a></p>\n",
        p = escape(&page.product),
        c = page.calibration_index,
        sn = escape(&page.calibration_serial),
        cpf = page.counts_per_force,
        fu = page.force_unit,
        cpt = page.counts_per_torque,
        tu = page.torque_unit,
        rate = page.rdt_rate_hz,
    )
}

#[cfg(test)]
mod tests {
    use crate::emulator::{Emulator, EmulatorConfig, MONITOR_LATCH_STATUS, MonitorCondition};
    use crate::netft_http::{self, ConfigPage};
    use crate::rdt::{RECORD_LEN, RdtCommand, RdtRecord, RdtRequest};
    use std::net::UdpSocket;
    use std::time::{Duration, Instant};

    fn send(sock: &UdpSocket, command: RdtCommand, count: u32) {
        sock.send(&RdtRequest { command, sample_count: count }.encode()).unwrap();
    }

    /// The next datagram's records (the test fails after 2 s without one).
    fn records(sock: &UdpSocket) -> Vec<RdtRecord> {
        let mut buf = [0u8; 2048];
        let n = sock.recv(&mut buf).expect("a datagram within the timeout");
        assert_eq!(n % RECORD_LEN, 0, "{n} bytes");
        buf[..n].chunks_exact(RECORD_LEN).map(|c| RdtRecord::decode(c.try_into().unwrap())).collect()
    }

    fn page(emu: &crate::emulator::EmulatorHandle) -> ConfigPage {
        netft_http::read_config(emu.http_addr(), Duration::from_secs(2)).unwrap()
    }

    /// Waits (bounded) until a record satisfies `f`; returns it.
    fn until(sock: &UdpSocket, f: impl Fn(&RdtRecord) -> bool) -> RdtRecord {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            assert!(Instant::now() < deadline, "no such record within 5 s");
            if let Some(r) = records(sock).into_iter().find(|r| f(r)) {
                return r;
            }
        }
    }

    #[test]
    fn multi_unit_streaming_and_the_threshold_latch_behave_as_the_box() {
        // Fz carries the vehicle's weight (well above 1e5 counts) until the software bias.
        let monitor = MonitorCondition { axis: "fz".into(), above_counts: 100_000, output_code: 7 };
        let cfg = EmulatorConfig {
            rdt_port: 0,
            link_port: 0,
            calibration_serial: "FT-TEST-7".into(),
            calibration_index: 3,
            monitor: Some(monitor),
            ..EmulatorConfig::default()
        };
        let emu = Emulator::bind(&cfg).unwrap().spawn().unwrap();
        let before = page(&emu);
        assert_eq!((before.calibration_serial.as_str(), before.calibration_index), ("FT-TEST-7", 3));
        assert_eq!((before.counts_per_force, before.force_unit.as_str()), (1e6, "N"));
        assert_eq!((before.rdt_rate_hz, before.rdt_buffer_records), (1000.0, 10));
        assert!(!before.latched, "nothing streamed yet");

        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.connect(emu.rdt_addr()).unwrap();
        sock.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        // 0x0004 with a count: one record per datagram, sequence from 1, then silence.
        send(&sock, RdtCommand::StartMultiUnit, 5);
        let got: Vec<RdtRecord> = (0..5).flat_map(|_| records(&sock)).collect();
        assert_eq!(got.iter().map(|r| r.rdt_sequence).collect::<Vec<_>>(), [1, 2, 3, 4, 5]);
        assert!(
            got.iter().all(|r| r.status & MONITOR_LATCH_STATUS != 0),
            "|Fz| > threshold latches: {got:?}"
        );
        sock.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
        let mut buf = [0u8; 64];
        assert!(sock.recv(&mut buf).is_err(), "the stream stops after its count");
        sock.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let latched = page(&emu);
        assert!(latched.latched && latched.status & MONITOR_LATCH_STATUS != 0, "{latched:?}");
        assert_eq!(latched.latch_output, 7);

        // Unloaded by the software bias: the condition no longer holds, the latch still does.
        send(&sock, RdtCommand::StartMultiUnit, 0);
        send(&sock, RdtCommand::SetSoftwareBias, 0);
        let r = until(&sock, |r| r.counts[2].abs() < 100_000);
        assert!(r.status & MONITOR_LATCH_STATUS != 0, "still latched after the load went away: {r:?}");
        assert_ne!(page(&emu).bias, [0; 6], "the page shows the bias");
        // 0x0041 resets it; it stays reset while the condition does not hold.
        send(&sock, RdtCommand::ResetThresholdLatch, 0);
        let r = until(&sock, |r| r.status == 0);
        let later: Vec<RdtRecord> =
            (0..20).flat_map(|_| records(&sock)).filter(|x| x.rdt_sequence > r.rdt_sequence).collect();
        assert!(later.iter().all(|x| x.status == 0), "{later:?}");
        assert!(!page(&emu).latched);
        send(&sock, RdtCommand::Stop, 0);
        assert_eq!(emu.stop().bad_requests, 0, "every command was understood");
    }

    #[test]
    fn the_page_answers_http_like_the_box() {
        let cfg = EmulatorConfig {
            rdt_port: 0,
            link_port: 0,
            counts_per_force: Some(2.5e6),
            ..EmulatorConfig::default()
        };
        let emu = Emulator::bind(&cfg).unwrap().spawn().unwrap();
        let xml = netft_http::get(emu.http_addr(), "/netftapi2.xml?index=0", Duration::from_secs(2)).unwrap();
        assert!(xml.starts_with("<?xml") && xml.contains("<cfgcpf>2500000</cfgcpf>"), "{xml}");
        let e = netft_http::get(emu.http_addr(), "/nothing.htm", Duration::from_secs(2)).unwrap_err();
        assert!(e.to_string().contains("404"), "{e}");
        assert!(
            netft_http::get(emu.http_addr(), "/", Duration::from_secs(2)).unwrap().contains("netftapi2.xml")
        );
    }
}
