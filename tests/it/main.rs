//! The integration tests, one binary so the support code and every dependency link once.
//! Tests named `rt_…` run in real time (seconds each); skip them locally with
//! `cargo test --test it -- --skip rt_`.
#![allow(clippy::unwrap_used)]

mod support;

mod agent_client;
mod agents;
mod analyze;
mod analyze_delay;
mod analyze_loop;
mod check_cli;
mod cli_conventions;
mod controller_lifecycle;
mod dashboard;
mod deploy;
mod exit_codes;
mod foxglove;
mod fuzz_seeds;
mod harden_doors;
mod harden_restart;
mod harden_runs;
mod harden_schemas;
mod identify_cli;
mod layers;
mod openapi_client;
mod regress_cli;
mod rig_bench;
mod rig_emulator;
mod rig_safety;
mod rig_trust;
mod run_cli;
mod scenario_library;
mod scenario_params;
mod scenario_results;
mod script_memory;
mod server_api;
mod server_auth;
mod server_cli;
mod server_harden;
mod server_identify;
mod server_limits;
mod server_live;
mod server_load;
mod server_observability;
mod server_openapi;
mod server_restart;
mod server_rig;
mod server_shutdown;
mod server_suites;
mod sessions;
mod tunnel_cards;
mod verdicts;
mod verdicts_server;
