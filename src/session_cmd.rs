//! `hssv session open|close|note|report`: a tunnel session on a server (token from
//! HSSV_TOKEN; opening and closing need an operator's, a note anyone's who may write).

use crate::exit::CommandError;
use api::{NewSession, Note, Session, SessionReport};
use client::{Client, Reply};

/// `hssv session` subcommands.
#[derive(clap::Subcommand)]
pub enum SessionCommand {
    /// Opens a session; runs queued until it is closed belong to it. Prints its id.
    Open {
        /// The tunnel's name.
        #[arg(long)]
        tunnel: String,
        /// The vehicle version flown: a preset, or a stored vehicle's name or name@N.
        #[arg(long)]
        vehicle: String,
        /// A controller the session's runs may fly (repeatable).
        #[arg(long = "controller", value_name = "ID")]
        controllers: Vec<String>,
        /// A member of the crew (repeatable).
        #[arg(long = "crew", value_name = "NAME")]
        crew: Vec<String>,
        /// What the day is for.
        #[arg(long)]
        purpose: String,
        /// The tunnel conditions a rig run needs, as JSON (docs/sessions.md): e.g.
        /// '{"speed_m_s":{"min":4.3,"max":4.5},"cavity_established":true,"wait_s":60}'.
        #[arg(long, value_name = "JSON")]
        preconditions: Option<String>,
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Closes a session (a second close is refused).
    Close {
        /// The session's id.
        id: i64,
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Adds a time-stamped note; written during a run, it is attached to that run.
    Note {
        /// The session's id.
        id: i64,
        /// The note's text.
        text: String,
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// The session's facts, every run in order with its verdict, the per-scenario statistics and the notes.
    Report {
        /// The session's id.
        id: i64,
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
        /// Print JSON instead of text.
        #[arg(long, conflicts_with = "html")]
        json: bool,
        /// Write the report as one offline HTML page to FILE (printable to PDF by a browser).
        #[arg(long, value_name = "FILE")]
        html: Option<std::path::PathBuf>,
    },
}

fn ok(r: Reply, what: &str) -> Result<Reply, CommandError> {
    if (200..300).contains(&r.status) {
        Ok(r)
    } else {
        Err(CommandError::answer(r.status, format!("{what}: {}", r.problem())))
    }
}

fn pretty<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).unwrap_or_default()
}

fn facts(s: &Session) -> String {
    let state = match (&s.closed_at, &s.closed_by) {
        (Some(at), Some(by)) => format!("closed by {by} at {at}"),
        _ => "open".to_string(),
    };
    let or_none = |v: &[String]| if v.is_empty() { "—".to_string() } else { v.join(", ") };
    format!(
        "session {}  {}\ntunnel       {}\nvehicle      {}\ncontrollers  {}\ncrew         {}\npurpose      {}\nopened       by {} at {}\nruns         {}\nnotes        {}\n",
        s.id,
        state,
        s.tunnel,
        s.vehicle,
        or_none(&s.controllers),
        or_none(&s.crew),
        s.purpose,
        s.opened_by,
        s.opened_at,
        if s.runs.is_empty() {
            "—".to_string()
        } else {
            s.runs.iter().map(i64::to_string).collect::<Vec<_>>().join(", ")
        },
        s.notes,
    )
}

fn note_line(n: &Note) -> String {
    let run = n.run_id.map_or_else(String::new, |r| format!(" (run {r})"));
    format!("{}  {}{}: {}", n.at, n.author, run, n.text)
}

/// Runs the subcommand; the text (or JSON) to print, or the error.
pub fn run(cmd: SessionCommand) -> Result<String, CommandError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CommandError::Environment(e.to_string()))?;
    let client = |server: Option<String>| Client::new(&crate::cli::server_url(server));
    rt.block_on(async move {
        match cmd {
            SessionCommand::Open {
                tunnel,
                vehicle,
                controllers,
                crew,
                purpose,
                preconditions,
                server,
                json,
            } => {
                let preconditions = match preconditions {
                    Some(text) => Some(serde_json::from_str(&text).map_err(|e| {
                        CommandError::Input(format!("--preconditions is not the preconditions' JSON: {e}"))
                    })?),
                    None => None,
                };
                let req = NewSession { tunnel, vehicle, controllers, crew, purpose, preconditions };
                let s: Session = ok(client(server)?.open_session(&req).await?, "open a session")?.parse()?;
                Ok(if json { pretty(&s) } else { facts(&s) })
            }
            SessionCommand::Close { id, server, json } => {
                let s: Session =
                    ok(client(server)?.close_session(id).await?, &format!("close session {id}"))?.parse()?;
                Ok(if json { pretty(&s) } else { facts(&s) })
            }
            SessionCommand::Note { id, text, server, json } => {
                let n: Note =
                    ok(client(server)?.note(id, &text).await?, &format!("note in session {id}"))?.parse()?;
                Ok(if json { pretty(&n) } else { note_line(&n) })
            }
            SessionCommand::Report { id, server, json: _, html: Some(file) } => {
                let page =
                    ok(client(server)?.session_report_html(id).await?, &format!("session {id}'s report"))?;
                std::fs::write(&file, page.text()).map_err(|e| {
                    CommandError::Environment(format!("writing the report to {}: {e}", file.display()))
                })?;
                Ok(format!("session {id}'s report written to {}", file.display()))
            }
            SessionCommand::Report { id, server, json, html: None } => {
                let r: SessionReport =
                    ok(client(server)?.session_report(id).await?, &format!("session {id}'s report"))?
                        .parse()?;
                if json {
                    return Ok(pretty(&r));
                }
                let mut out = facts(&r.session);
                out += "\nruns\n";
                for run in &r.runs {
                    let verdict = run.verdict.map_or("-", |v| v.as_str());
                    out += &format!(
                        "  {:>6}  {:<24} {:<10} {:<12} {}\n",
                        run.id, run.scenario.name, run.backend, run.status, verdict
                    );
                }
                out += "\nper scenario (runs, passed, failed, other)\n";
                for s in &r.scenarios {
                    out +=
                        &format!("  {:<24} {} {} {} {}\n", s.scenario, s.runs, s.passed, s.failed, s.other);
                }
                out += "\nnotes\n";
                for n in &r.notes {
                    out += &format!("  {}\n", note_line(n));
                }
                Ok(out)
            }
        }
    })
}
