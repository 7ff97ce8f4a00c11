//! The hssv server: REST and WebSocket API, the run queue and the SQLite store.
//!
//! Not built yet; see `ARCHITECTURE.md`. It depends on `runner` and holds no physics.
