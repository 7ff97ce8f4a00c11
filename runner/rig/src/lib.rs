//! The real rig's I/O (design decision 2 (ARCHITECTURE.md), docs/model.md §13): the ATI Net F/T transducer over
//! UDP "RDT", the flight-computer / servo / gust-generator link, the [`RigBackend`] that
//! puts both behind the `TransducerBackend` trait, and an emulator of the whole tunnel
//! for tests and for labs without water. The wire formats are in `docs/rig-protocol.md`.

pub mod backend;
pub mod conditions;
pub mod config;
pub mod emulator;
pub mod exclusive;
pub mod gate;
pub mod link;
pub mod link_client;
#[allow(unsafe_code)]
pub mod lock;
pub mod loop_delay;
pub mod netft_http;
pub mod rdt;
pub mod rdt_client;
pub mod realtime;
#[allow(unsafe_code)]
pub mod rt;
pub mod sample_clock;
pub mod sequence;
pub mod slot;

pub use backend::RigBackend;
pub use config::{LinkMode, RdtMode, RigConfig};
