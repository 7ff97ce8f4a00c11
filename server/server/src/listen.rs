//! The listener: accepts connections, caps how many one client address holds, and serves
//! each over HTTP/1 with read timeouts on the request head and body (`[limits]`), so a
//! client that stalls (slowloris) holds neither a connection nor a handler for long.
//!
//! A connection over the cap is answered 503 and closed; the count covers upgraded
//! WebSockets too (the slot travels with the socket). The head timeout also closes an idle
//! keep-alive connection. The body timeout is a read timeout: a request body that sends
//! nothing for `body_timeout_s` ends its request with 408 (a slow but moving upload goes on).

use crate::error::BodyStalled;
use axum::Router;
use axum::body::{Body, Bytes, HttpBody};
use axum::extract::Request;
use axum::middleware::Next;
use axum::response::Response;
use hyper::body::Frame;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use std::collections::HashMap;
use std::future::Future;
use std::net::IpAddr;
use std::pin::Pin;
use std::sync::{Arc, Mutex, PoisonError};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;

/// The connection limits of `[limits]`, as the listener applies them.
#[derive(Clone, Copy, Debug)]
pub struct ConnLimits {
    /// Longest wait for a whole request head (and for the next one on a kept-alive connection).
    pub header_timeout: Duration,
    /// Longest wait for the next bytes of a request body.
    pub body_timeout: Duration,
    /// Most connections one client address holds at once.
    pub per_ip: usize,
}

/// Open connections by client address.
type Counts = Arc<Mutex<HashMap<IpAddr, usize>>>;

/// One connection's place in its address's count, given back when dropped.
struct Slot {
    counts: Counts,
    ip: IpAddr,
}

impl Slot {
    /// A place for one more connection from `ip`, unless it holds `cap` already.
    fn take(counts: &Counts, ip: IpAddr, cap: usize) -> Option<Self> {
        let mut c = counts.lock().unwrap_or_else(PoisonError::into_inner);
        let n = c.entry(ip).or_insert(0);
        if *n >= cap {
            return None;
        }
        *n += 1;
        Some(Self { counts: counts.clone(), ip })
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut c = self.counts.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(n) = c.get_mut(&self.ip) {
            *n -= 1;
            if *n == 0 {
                c.remove(&self.ip);
            }
        }
    }
}

/// A socket holding its [`Slot`] for as long as it lives (through a WebSocket upgrade too).
struct Counted {
    tcp: TcpStream,
    _slot: Slot,
}

impl AsyncRead for Counted {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.tcp).poll_read(cx, buf)
    }
}

impl AsyncWrite for Counted {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.tcp).poll_write(cx, buf)
    }
    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.tcp).poll_flush(cx)
    }
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.tcp).poll_shutdown(cx)
    }
    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.tcp).poll_write_vectored(cx, bufs)
    }
    fn is_write_vectored(&self) -> bool {
        self.tcp.is_write_vectored()
    }
}

/// The answer to a connection over the cap (written once, without waiting on the client).
fn over_cap(cap: usize) -> Vec<u8> {
    let body = format!(
        "{{\"code\":\"too_many_connections\",\"message\":\"this address holds {cap} connections \
         already (limits.connections_per_ip); close one and retry\"}}"
    );
    format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\nconnection: close\r\n\
         retry-after: 1\r\ncontent-length: {}\r\n\r\n{body}",
        body.len()
    )
    .into_bytes()
}

/// Serves `router` on `listener` until `signal` resolves, then stops accepting, lets every
/// connection finish its request and waits until they are closed (as `axum::serve` does).
pub async fn serve(
    listener: TcpListener,
    router: Router,
    limits: ConnLimits,
    signal: impl Future<Output = ()> + Send,
) -> std::io::Result<()> {
    let counts: Counts = Arc::default();
    let (stop, stopping) = watch::channel(false);
    let (open, open_rx) = watch::channel(());
    let mut signal = std::pin::pin!(signal);
    loop {
        let (tcp, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    // Out of descriptors and the like: pause rather than spin.
                    tracing::warn!("accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
            _ = &mut signal => break,
        };
        let Some(slot) = Slot::take(&counts, peer.ip(), limits.per_ip) else {
            crate::metrics::CONNECTIONS_REFUSED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let _ = tcp.try_write(&over_cap(limits.per_ip));
            continue;
        };
        let _ = tcp.set_nodelay(true);
        let io = TokioIo::new(Counted { tcp, _slot: slot });
        let service = TowerToHyperService::new(router.clone());
        let mut stopping = stopping.clone();
        let open_rx = open_rx.clone();
        tokio::spawn(async move {
            let mut builder = hyper::server::conn::http1::Builder::new();
            builder.timer(TokioTimer::new()).header_read_timeout(limits.header_timeout);
            let conn = builder.serve_connection(io, service).with_upgrades();
            let mut conn = std::pin::pin!(conn);
            let stop = tokio::select! {
                _ = conn.as_mut() => false,
                _ = stopping.wait_for(|s| *s) => true,
            };
            if stop {
                conn.as_mut().graceful_shutdown();
                let _ = conn.await;
            }
            drop(open_rx);
        });
    }
    drop(listener);
    drop(open_rx);
    let _ = stop.send(true);
    open.closed().await;
    Ok(())
}

/// The middleware giving every request body the read timeout.
pub async fn body_timeout(
    axum::extract::State(limit): axum::extract::State<Duration>,
    req: Request,
    next: Next,
) -> Response {
    next.run(req.map(|b| Body::new(Timed::new(b, limit)))).await
}

/// A body whose every frame must come within `limit` of the read that waited for it (the
/// clock starts when the handler first waits, so a handler that reads late is not penalised).
struct Timed {
    inner: Body,
    limit: Duration,
    sleep: Pin<Box<tokio::time::Sleep>>,
    /// Whether `sleep` runs for the frame being waited for.
    armed: bool,
}

impl Timed {
    fn new(inner: Body, limit: Duration) -> Self {
        Self { inner, limit, sleep: Box::pin(tokio::time::sleep(limit)), armed: false }
    }
}

impl HttpBody for Timed {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Self::Data>, Self::Error>>> {
        let this = &mut *self;
        match Pin::new(&mut this.inner).poll_frame(cx) {
            Poll::Ready(r) => {
                this.armed = false;
                Poll::Ready(r)
            }
            Poll::Pending => {
                if !this.armed {
                    this.armed = true;
                    this.sleep.as_mut().reset(tokio::time::Instant::now() + this.limit);
                }
                match this.sleep.as_mut().poll(cx) {
                    Poll::Ready(()) => Poll::Ready(Some(Err(axum::Error::new(BodyStalled(this.limit))))),
                    Poll::Pending => Poll::Pending,
                }
            }
        }
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> hyper::body::SizeHint {
        self.inner.size_hint()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_count_per_address_and_come_back_when_dropped() {
        let counts: Counts = Arc::default();
        let a: IpAddr = "10.0.0.1".parse().unwrap();
        let b: IpAddr = "10.0.0.2".parse().unwrap();
        let one = Slot::take(&counts, a, 2).unwrap();
        let two = Slot::take(&counts, a, 2).unwrap();
        assert!(Slot::take(&counts, a, 2).is_none(), "the third from one address");
        assert!(Slot::take(&counts, b, 2).is_some(), "another address has its own count");
        drop(one);
        assert!(Slot::take(&counts, a, 2).is_some());
        drop(two);
        assert!(counts.lock().unwrap().get(&b).is_none(), "an address with none open is forgotten");
    }

    #[test]
    fn a_stall_is_found_through_the_error_chain() {
        use crate::error::is_stalled;
        let e = axum::Error::new(BodyStalled(Duration::from_secs(1)));
        assert!(is_stalled(&e));
        let other = std::io::Error::other("reset");
        assert!(!is_stalled(&other));
    }
}
