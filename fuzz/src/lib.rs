//! The fuzz targets' bodies (`fuzz/targets.rs`), for the binaries in `fuzz_targets/`.
#[path = "../targets.rs"]
pub mod targets;
