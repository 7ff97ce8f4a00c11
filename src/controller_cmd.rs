//! `hssv controller list|show|verify|approve|retire`: controller versions and their promotion
//! state on a server (token from HSSV_TOKEN; approve and retire need an operator's).

use crate::exit::CommandError;
use crate::regress_cmd::{RegressArgs, run as regress};
use server::promotion::{ControllerVersion, ControllerVersionList};
use std::path::PathBuf;

/// `hssv controller` subcommands.
#[derive(clap::Subcommand)]
pub enum ControllerCommand {
    /// Every version with its state.
    List {
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
        /// Print the API's JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// One version (NAME@VERSION, a preset, a hash or a stored name): state, suite, approval.
    Show {
        /// The version: NAME@VERSION, a preset, a hash or a stored name.
        id: String,
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
        /// Print the API's JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Runs a verification suite (one of the server's `[promotion] suites`) on the server with
    /// exactly this version; a pass verifies it.
    Verify {
        /// The version: NAME@VERSION, a preset, a hash or a stored name.
        id: String,
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
        /// The suite folder (default the nightly one).
        #[arg(long, default_value = "scenarios/regression")]
        suite: PathBuf,
        /// Every case flies this vehicle (a preset or a stored NAME@VERSION, e.g. the one the
        /// controller was designed for), judged against the suite's baseline for it.
        #[arg(long, value_name = "NAME@VERSION")]
        vehicle: Option<String>,
    },
    /// Approves a verified version for the rig (operator).
    Approve {
        /// The version: NAME@VERSION, a preset, a hash or a stored name.
        id: String,
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
    },
    /// Retires a version: it never flies again (operator).
    Retire {
        /// The version: NAME@VERSION, a preset, a hash or a stored name.
        id: String,
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
    },
}

fn line(v: &ControllerVersion) -> String {
    let mut s = format!("{:<32} {:<20} {:<20}", v.id, v.state, v.hash);
    if let Some(b) = &v.approved_by {
        s += &format!(" approved by {b}");
    }
    if let Some(id) = v.verified_suite_id {
        s += &format!(" verified by suite {id}");
    }
    s
}

fn detail(v: &ControllerVersion) -> String {
    let o = |x: &Option<String>| x.clone().unwrap_or_else(|| "—".into());
    format!(
        "{} ({} {}, {})\nstate      {}\nverified   suite {} ({}, content {}) at {}\napproved   by {} at {}\nfailed     suite {} at {}\nretired    by {} at {}\nrig        {}\n",
        v.id,
        v.origin,
        v.name,
        v.hash,
        v.state,
        v.verified_suite_id.map_or("—".into(), |i| i.to_string()),
        o(&v.verified_suite),
        o(&v.verified_suite_hash),
        o(&v.verified_at),
        o(&v.approved_by),
        o(&v.approved_at),
        v.failed_suite_id.map_or("—".into(), |i| i.to_string()),
        o(&v.failed_at),
        o(&v.retired_by),
        o(&v.retired_at),
        v.missing.as_ref().map_or_else(|| "may fly".to_string(), |m| format!("refused; missing: {m}")),
    )
}

/// Runs the subcommand; the text to print, or why not (a suite that did not pass: exit 1).
pub fn run(cmd: ControllerCommand) -> Result<String, CommandError> {
    fn err2(e: impl std::fmt::Display) -> CommandError {
        CommandError::Input(e.to_string())
    }
    let call =
        |server: Option<String>, method: &str, path: String| -> Result<serde_json::Value, CommandError> {
            let url = crate::cli::server_url(server);
            let client = client::Client::new(&url)?;
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .map_err(|e| CommandError::Environment(e.to_string()))?;
            let r = rt.block_on(async {
                if method == "GET" {
                    client.get(&path).await
                } else {
                    client.post_json(&path, &serde_json::json!({})).await
                }
            })?;
            if !(200..300).contains(&r.status) {
                return Err(CommandError::answer(r.status, format!("{method} {path}: {}", r.problem())));
            }
            Ok(r.json()?)
        };
    let version = |v: serde_json::Value| -> Result<ControllerVersion, CommandError> {
        serde_json::from_value(v)
            .map_err(|e| err2(format!("the server's answer is not a controller version: {e}")))
    };
    match cmd {
        ControllerCommand::List { server, json } => {
            let v = call(server, "GET", "/api/v1/controller-versions".into())?;
            let list: ControllerVersionList = serde_json::from_value(v).map_err(|e| err2(e.to_string()))?;
            Ok(if json {
                serde_json::to_string_pretty(&list).unwrap_or_default()
            } else {
                list.controllers.iter().map(line).collect::<Vec<_>>().join("\n")
            })
        }
        ControllerCommand::Show { id, server, json } => {
            let v = version(call(server, "GET", format!("/api/v1/controllers/{id}/state"))?)?;
            Ok(if json { serde_json::to_string_pretty(&v).unwrap_or_default() } else { detail(&v) })
        }
        ControllerCommand::Approve { id, server } => {
            Ok(detail(&version(call(server, "POST", format!("/api/v1/controllers/{id}/approve"))?)?))
        }
        ControllerCommand::Retire { id, server } => {
            Ok(detail(&version(call(server, "POST", format!("/api/v1/controllers/{id}/retire"))?)?))
        }
        ControllerCommand::Verify { id, server, suite, vehicle } => {
            let args = RegressArgs {
                dir: suite,
                baseline: None,
                update_baseline: false,
                junit: None,
                report: None,
                server: Some(crate::cli::server_url(server.clone())),
                controller: Some(id.clone()),
                out: None,
                record: None,
                threads: 0,
                content_hash: false,
                vehicle,
            };
            let out = regress(&args)?;
            // A suite the server does not name in [promotion] suites, or one judged with other
            // content than its pinned hash, is evidence only: nothing was verified or revoked.
            if let Some(note) = out.stored.as_ref().and_then(|s| s.promotion_note.clone()) {
                return Err(CommandError::Input(format!("{id} is not verified: {note}")));
            }
            match out.code {
                0 => Ok(detail(&version(call(server, "GET", format!("/api/v1/controllers/{id}/state"))?)?)),
                1 => Err(CommandError::Failed(format!("the suite did not pass with {id}: not verified"))),
                _ => Err(CommandError::Input(format!("the suite errored with {id}: not verified"))),
            }
        }
    }
}
