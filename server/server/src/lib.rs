//! The hssv server: REST under `/api/v1`, live telemetry over a WebSocket, the persistent
//! run queue and its scheduler, and the SQLite store. It hands plans to `campaign` and
//! stores what comes back; it holds no physics (see `ARCHITECTURE.md`).
//!
//! [`start`] opens the store, recovers the queue and binds; [`client`] is the HTTP and
//! WebSocket client the `hssv` binary's commands and the tests use.

/// The agents' coordinator is its own crate (below the server); `crate::agents::…` and
/// `crate::recovery::…` paths stay.
pub use ::agents;
pub use ::agents::recovery;
pub mod api;
pub mod auth;
/// The HTTP client is its own crate (beside `api`); `crate::client::…` paths stay.
pub use ::client;
pub mod clock;
pub mod compile;
pub mod config;
pub mod cron;
pub mod error;
/// The live fan-out is its own crate (below the server); `crate::live::…` and
/// `crate::foxglove::…` paths stay.
pub use ::live;
pub use ::live::foxglove;
pub mod guard;
pub mod limits;
pub mod listen;
pub mod logging;
pub mod metrics;
pub mod promotion;
pub mod queue;
pub mod revocation;
pub mod schedule;
pub mod session_html;
/// The store is its own crate (the only one with SQL); `crate::store::…` paths stay.
pub use ::store;
pub mod submission;
pub mod suite;
pub mod verification;
pub mod views;

pub use config::Config;

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

/// How long a shutdown waits, after the grace, for stopped runs to store what they have
/// (a stopped run ends within one loop step; storing takes milliseconds).
const SHUTDOWN_STORE: Duration = Duration::from_millis(800);

/// After a signal, the process ends at the latest this long after the grace, whatever a
/// run or a connection is doing (the store is WAL: an exit loses no committed write).
const SHUTDOWN_HARD: Duration = Duration::from_millis(950);

/// Everything a handler can reach; cheap to clone.
#[derive(Clone)]
pub struct App {
    pub store: store::Store,
    pub hub: Arc<live::Hub>,
    pub queue: queue::Queue,
    pub config: Arc<Config>,
    /// The per-token request rate (`[limits]`).
    pub rate: Arc<limits::RateLimiter>,
    /// The time the suite schedule keeps (a test clock with `test_clock = true`).
    pub clock: clock::Clock,
    pub suites: Arc<suite::Suites>,
    /// The coordinator of remote agents.
    pub agents: Arc<agents::Coordinator>,
    /// What requests and connections with a token wait on to end when it is revoked.
    pub revocations: Arc<revocation::Revocations>,
    /// One permit per script that may compile at once (`limits.compiles`).
    pub compiles: Arc<tokio::sync::Semaphore>,
}

/// Why a server did not start or stopped with a failure; each keeps its source.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    #[error("data folder {path}: {source}")]
    DataFolder { path: String, source: std::io::Error },
    #[error(transparent)]
    Store(#[from] store::StoreError),
    #[error("cannot listen on {addr}: {source}")]
    Listen { addr: SocketAddr, source: std::io::Error },
    #[error("the server failed: {0}")]
    Serve(std::io::Error),
    #[error("the server task failed: {0}")]
    Task(#[from] tokio::task::JoinError),
}

/// The command line reports a server error as its message.
impl From<ServeError> for String {
    fn from(e: ServeError) -> Self {
        e.to_string()
    }
}

/// A server that is listening: its address, and a way to stop it.
pub struct Running {
    /// The bound address (the real port when the configuration asked for port 0).
    pub addr: SocketAddr,
    stop: tokio::sync::watch::Sender<bool>,
    task: tokio::task::JoinHandle<Result<(), ServeError>>,
}

impl Running {
    /// Asks the server to stop (as Ctrl-C does) and waits until it has.
    pub async fn stop(self) -> Result<(), ServeError> {
        let _ = self.stop.send(true);
        self.task.await?
    }

    /// Waits until the server stops (after a signal or [`Running::stop`]).
    pub async fn wait(self) -> Result<(), ServeError> {
        self.task.await?
    }
}

/// Binds the address, opens the data folder and the store, recovers the queue and starts
/// listening. A stop
/// (Ctrl-C, SIGTERM or [`Running::stop`]) closes live connections, stops running runs
/// (stored as `interrupted`) and keeps queued runs for the next start.
pub async fn start(config: Config) -> Result<Running, ServeError> {
    let config = config.resolved()?;
    // The address first: a port in use is refused before anything touches the disk.
    let addr = config.bind_addr()?;
    let listener =
        tokio::net::TcpListener::bind(addr).await.map_err(|source| ServeError::Listen { addr, source })?;
    let addr = listener.local_addr().map_err(|source| ServeError::Listen { addr, source })?;
    let folder = |source| ServeError::DataFolder { path: config.data.display().to_string(), source };
    std::fs::create_dir_all(&config.data).map_err(folder)?;
    let data = config.data.canonicalize().map_err(folder)?;
    let config = Config { data, ..config };
    let location = config.db_location()?;
    let store = store::Store::open_at(&location).await?;
    let hub = Arc::new(live::Hub::new(
        config.live_default_rate_hz,
        config.live_max_rate_hz,
        config.limits.live_history_samples,
    ));
    let rig = config.rig.clone();
    let local_rig = if config.agents.remote_rig { None } else { rig.clone() };
    let queue = queue::Queue::start(
        store.clone(),
        hub.clone(),
        config.data.clone(),
        config.sim_slots,
        local_rig,
        &config.agents,
    )
    .await?;
    let coordinator = agents::Coordinator::new(
        store.clone(),
        hub.clone(),
        Arc::new(queue.clone()),
        config.data.clone(),
        config.agents.clone(),
        rig,
    );
    let reaper = coordinator.spawn_reaper();
    if !config.no_auth && store.live_tokens().await? == 0 {
        eprintln!(
            "hssv serve: no API token yet; every request will be refused (401) until an operator \
             creates one:\n  hssv token create --role operator --name admin --data {}",
            config.data.display()
        );
    }
    let rate = Arc::new(limits::RateLimiter::new(config.limits.rate_per_s, config.limits.rate_burst));
    let grace = Duration::from_secs_f64(config.shutdown_grace_s);
    tracing::info!(%addr, auth = !config.no_auth, "listening");
    let interrupted =
        store.interrupt_suites(clock::now_ms(), "the server stopped while the suite ran").await?;
    if interrupted > 0 {
        eprintln!("hssv serve: {interrupted} suite run(s) left running by the last server marked error");
    }
    let revocations = Arc::new(revocation::Revocations::default());
    let sweep = revocations.spawn_sweep(store.clone());
    let clock = if config.test_clock { clock::Clock::test(clock::now_ms()) } else { clock::Clock::system() };
    let compiles = Arc::new(tokio::sync::Semaphore::new(config.limits.compiles));
    let app = App {
        store: store.clone(),
        hub: hub.clone(),
        queue: queue.clone(),
        config: Arc::new(config),
        rate,
        clock,
        suites: Arc::default(),
        agents: coordinator,
        revocations,
        compiles,
    };
    let schedule = schedule::spawn(app.clone());
    let connections = app.config.limits.connections();
    let router = api::router(app);
    let (stop, mut stopped) = tokio::sync::watch::channel(false);
    let task = tokio::spawn(async move {
        let signal = async move {
            tokio::select! {
                _ = stopped.wait_for(|s| *s) => {}
                _ = shutdown_signal() => {
                    // Only for a signal: an in-process stop (tests, embedding) never exits the process.
                    let limit = grace + SHUTDOWN_HARD;
                    std::thread::spawn(move || {
                        std::thread::sleep(limit);
                        eprintln!("hssv serve: still stopping {limit:?} after the signal: exiting now");
                        std::process::exit(1);
                    });
                }
            }
            // Runs stop and store themselves while the API still answers; then the live
            // connections close and the listener drains.
            if let Some(s) = schedule {
                s.abort();
            }
            reaper.abort();
            sweep.abort();
            tracing::info!("stopping: no new runs; running ones have {grace:?} to finish");
            queue.shut_down(grace, SHUTDOWN_STORE).await;
            hub.shut_down();
        };
        let served = listen::serve(listener, router, connections, signal).await;
        store.close().await;
        tracing::info!("stopped; the database is closed");
        served.map_err(ServeError::Serve)
    });
    Ok(Running { addr, stop, task })
}

/// Ctrl-C, or SIGTERM on Unix (the server's stop, and `hssv agent`'s).
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
