//! The `hssv` command line: parses arguments and calls the runner and server.

mod agent_cmd;
mod bench;
mod cli;
mod controller_cmd;
mod design_cmd;
mod exit;
mod identify_cmd;
mod regress_cmd;
mod rig_cmd;
mod run_cmd;

use clap::{Parser, Subcommand};
use exit::CommandError;
use std::process::ExitCode;

// Counts what each scenario compilation holds, so a script meets its memory ceiling
// (`[limits] compile_memory_mb`) instead of taking the process down.
#[global_allocator]
static ALLOCATOR: scenario::memory::Budgeted = scenario::memory::Budgeted;

#[derive(Parser)]
#[command(
    name = "hssv",
    version,
    about = "Hybrid simulation of a supercavitating vehicle's pitch control",
    after_help = exit::HELP
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Trim, linearise and show the modes of a vehicle (docs/model.md §4–§5).
    Analyze {
        /// A preset name (e.g. tunnel-scale-2015) or a vehicle TOML file.
        #[arg(long)]
        vehicle: String,
        /// How the trim point is held: free flight or on the tunnel strut.
        #[arg(long, default_value = "supported")]
        trim: String,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
        /// A controller preset (e.g. reference) or JSON file: adds its loop analysis (docs/model.md §10).
        #[arg(long)]
        controller: Option<String>,
        /// The loop delay to analyse at, s (default: the delay the controller file records it was
        /// designed for, else the simulated loop's 0.1 s).
        #[arg(long, value_name = "SECONDS")]
        delay: Option<f64>,
    },
    /// Execute every run of a scenario here: metrics, checks and the verdict (exit 0 pass, 1 fail or inconclusive, 2 error).
    Run {
        /// The scenario (.rhai) file.
        file: std::path::PathBuf,
        /// Where the forces come from: sim (simulated transducer) or nonlinear (the prediction).
        #[arg(long)]
        backend: Option<String>,
        /// Seed of the run's random generators.
        #[arg(long)]
        seed: Option<u64>,
        /// Override a parameter, e.g. --set vehicle.fin_cl_alpha=3.6 (repeatable).
        #[arg(long = "set", value_name = "NAME=VALUE")]
        sets: Vec<String>,
        /// Folder for one MCAP recording per run.
        #[arg(long)]
        out: Option<std::path::PathBuf>,
        /// Which runs keep their recording in --out: all, failures or none (default: the
        /// script's record(...); all, or for a sweep of more than 100 points its failures and first point).
        #[arg(long, value_name = "POLICY")]
        record: Option<String>,
        /// Folder for one CSV per run: the samples and the nonlinear prediction beside them.
        #[arg(long, value_name = "DIR")]
        csv: Option<std::path::PathBuf>,
        /// Print one JSON object with the verdict and every run.
        #[arg(long)]
        json: bool,
    },
    /// Controller versions on a server and their promotion: list, show, verify, approve, retire.
    Controller {
        #[command(subcommand)]
        command: controller_cmd::ControllerCommand,
    },
    /// Design an H∞ mixed-sensitivity pitch-rate controller for a vehicle from a weights file.
    Design(design_cmd::DesignArgs),
    /// Fit the vehicle's coefficients, servo and gust from characterisation runs (docs/model.md §3, §8).
    Identify(identify_cmd::IdentifyArgs),
    /// Play the water tunnel: answer the ATI RDT protocol and the flight-computer link.
    RigEmulator(Box<rig_cmd::RigEmulatorArgs>),
    /// Run the regression suite of a folder here, against its baseline (exit 0 pass, 1 fail, 2 error).
    Regress(regress_cmd::RegressArgs),
    /// Fly runs for a server: claim them with a lease, fly them here, report them (token: HSSV_TOKEN).
    Agent(agent_cmd::AgentArgs),
    /// Serve the REST API, the live WebSocket and the run queue (first stdout line: `listening on URL`).
    Serve {
        /// A TOML configuration file (bind, data, sim_slots, body_limit_bytes, scenario_lib, …).
        #[arg(long)]
        config: Option<std::path::PathBuf>,
        /// Address to listen on (default 127.0.0.1:8080; port 0 picks a free one).
        #[arg(long)]
        bind: Option<String>,
        /// Folder of the database and the recordings (default ./data).
        #[arg(long)]
        data: Option<std::path::PathBuf>,
        /// The store: postgres://USER@HOST:PORT/DB (a lab's shared database) or sqlite:PATH
        /// (default: SQLite in the data folder, or the config's `[database] url`).
        #[arg(long)]
        database: Option<String>,
        /// Serve without API tokens, everyone an operator (refused unless --bind is loopback).
        #[arg(long)]
        no_auth: bool,
    },
    /// Create, list or revoke the server's API tokens (on the data folder; the server may run).
    Token {
        #[command(subcommand)]
        command: TokenCommand,
    },
    /// Queue a scenario on a server; with --watch, follow it (exit 0 pass, 1 fail, 2 error).
    Submit {
        /// The scenario (.rhai) file; its stem names the scenario on the server.
        file: std::path::PathBuf,
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
        /// Backend instead of the script's: sim, nonlinear or rig.
        #[arg(long)]
        backend: Option<String>,
        /// Override a parameter, e.g. --set controller.outer_kp=2.5 (repeatable).
        #[arg(long = "set", value_name = "NAME=VALUE")]
        sets: Vec<String>,
        /// Follow the runs and print the verdict.
        #[arg(long)]
        watch: bool,
        /// Higher runs first (FIFO within a priority).
        #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
        priority: i64,
        /// Publish live telemetry at wall-clock pace.
        #[arg(long)]
        realtime: bool,
        /// Which runs keep their recording on the server: all, failures or none (default: the
        /// script's record(...); all, or for a sweep of more than 100 points its failures and first point).
        #[arg(long, value_name = "POLICY")]
        record: Option<String>,
    },
    /// List or show the runs stored on a server.
    Runs {
        #[command(subcommand)]
        command: RunsCommand,
    },
    /// Benchmarks that need the whole system (not timed tests).
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
    /// Compile a scenario script to its plan and validate it; print the plan or the errors.
    Check {
        /// The scenario (.rhai) file.
        file: std::path::PathBuf,
        /// Print the plan as JSON instead of text.
        #[arg(long)]
        json: bool,
        /// The scenario library for `import` (default: the nearest `lib/` above the file).
        #[arg(long)]
        lib: Option<std::path::PathBuf>,
    },
}

/// Where `hssv token` finds the database: the server's config file and data folder.
#[derive(clap::Args)]
struct DataArgs {
    /// The server's TOML configuration file (its `data` folder).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Folder of the database (default ./data, or the config's).
    #[arg(long)]
    data: Option<std::path::PathBuf>,
    /// The server's database URL when it is not the data folder's SQLite file (postgres://…).
    #[arg(long)]
    database: Option<String>,
}

/// `hssv token` subcommands.
#[derive(Subcommand)]
enum TokenCommand {
    /// A new token for a role, printed once on stdout (only its hash is stored).
    Create {
        /// viewer (reads), engineer (also queues and cancels its own runs), operator (also the rig, any run, tokens).
        #[arg(long)]
        role: String,
        /// A name for the token (default ROLE-XXXXXX); runs it queues are owned by it.
        #[arg(long)]
        name: Option<String>,
        #[command(flatten)]
        at: DataArgs,
    },
    /// Every token: name, role, created, last used, revoked.
    List {
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        at: DataArgs,
    },
    /// Revoke a live token by name or id; it is refused from the next request on.
    Revoke {
        name: String,
        #[command(flatten)]
        at: DataArgs,
    },
}

/// `hssv bench` subcommands.
#[derive(Subcommand)]
enum BenchCommand {
    /// A rig run against `hssv rig-emulator` through `hssv serve` with live clients:
    /// period jitter, overruns, and the operator abort latency end to end.
    Realtime {
        /// Length of the timed rig run, s.
        #[arg(long, default_value_t = 60.0)]
        duration_s: f64,
        /// WebSocket clients watching the run.
        #[arg(long, default_value_t = 20)]
        clients: usize,
        /// Operator aborts timed after the run.
        #[arg(long, default_value_t = 5)]
        aborts: usize,
        /// Folder for the server's data (default a temporary folder).
        #[arg(long)]
        dir: Option<std::path::PathBuf>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
        /// Fly the rig runs on an `hssv agent --rig` process of their own, as a lab deploys
        /// it, instead of in the server.
        #[arg(long)]
        agent: bool,
    },
}

/// `hssv runs` subcommands.
#[derive(Subcommand)]
enum RunsCommand {
    /// Runs, newest first.
    List {
        #[arg(long)]
        server: Option<String>,
        /// queued, running, done, cancelled or interrupted.
        #[arg(long)]
        status: Option<String>,
        /// pass, fail, inconclusive, aborted, error or not_set.
        #[arg(long)]
        verdict: Option<String>,
        #[arg(long)]
        campaign: Option<i64>,
        #[arg(long)]
        scenario: Option<i64>,
        #[arg(long, default_value_t = 50)]
        limit: i64,
        #[arg(long)]
        json: bool,
    },
    /// One run: status, verdict, checks, metrics, recording.
    Show {
        id: i64,
        #[arg(long)]
        server: Option<String>,
        #[arg(long)]
        json: bool,
    },
}

/// The longest loop delay `analyze --delay` accepts, s (the delay line is sized from it).
const ANALYZE_DELAY_MAX_S: f64 = 2.0;

fn analyze(
    vehicle: &str,
    trim: &str,
    controller: Option<&str>,
    delay: Option<f64>,
    json: bool,
) -> model::Result<String> {
    if let Some(d) = delay.filter(|d| !(d.is_finite() && (0.0..=ANALYZE_DELAY_MAX_S).contains(d))) {
        return Err(model::Error::Config(format!(
            "--delay must be between 0 and {ANALYZE_DELAY_MAX_S} s, got {d}"
        )));
    }
    let mode = trim.parse()?;
    let vehicle = model::vehicle::Vehicle::load(vehicle)?;
    // An identified servo in the vehicle file is the one the loop analysis uses.
    let mut setup = model::analysis::LoopSetup {
        actuator: vehicle.config.actuator.unwrap_or_default(),
        ..model::analysis::LoopSetup::default()
    };
    let mut analysis = model::report::Analysis::new(vehicle, mode)?;
    let mut warnings = Vec::new();
    if let Some(name) = controller {
        let c = model::controller::Controller::load(name)?;
        let design = c.design_delay_s();
        let flown = sim::transducer::sim::SimConfig::default().delay_s;
        setup.delay_s = delay.or(design).unwrap_or(flown);
        let differs = |d: f64| (d - setup.delay_s).abs() > 1e-9;
        if let Some(d) = design.filter(|d| differs(*d)) {
            warnings.push(format!(
                "analysed at {} s, but controller '{name}' was designed for a loop delay of {d} s",
                setup.delay_s
            ));
        }
        if differs(flown) {
            warnings.push(format!(
                "analysed at {} s, but the simulated loop flies with a delay of {flown} s (backend.delay_s)",
                setup.delay_s
            ));
        }
        analysis = analysis.with_controller(&c, &setup)?;
    }
    Ok(if json {
        let mut v = analysis.to_json();
        if let Some(o) = v.as_object_mut() {
            o.insert("warnings".into(), serde_json::json!(warnings));
        }
        serde_json::to_string_pretty(&v).expect("a JSON value always serialises")
    } else {
        let lines: Vec<String> = warnings.iter().map(|w| format!("warning: {w}\n")).collect();
        format!("{}{}", lines.concat(), analysis.to_text())
    })
}

fn check(file: &std::path::Path, json: bool, lib: Option<std::path::PathBuf>) -> model::Result<String> {
    let options = scenario::ScenarioOptions { lib_dir: lib, ..Default::default() };
    let in_file = |e: model::Error| model::Error::Config(format!("{}: {e}", file.display()));
    let compiled = scenario::compile_file(file, &options).map_err(in_file)?;
    for line in &compiled.log {
        eprintln!("script: {line}");
    }
    let plan = compiled.plan;
    plan.validate(&plan::PlanLimits::default()).map_err(in_file)?;
    Ok(if json { plan.to_json() } else { plan.summary() })
}

/// Prints a result; a closed pipe (e.g. `| head`) is not an error worth a panic.
fn print_out(text: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout(), "{text}");
}

/// What a command that ran to its end prints, and its exit code (0 pass, 1 fail).
struct Done {
    out: Option<String>,
    code: u8,
}

impl Done {
    /// Printed output, exit 0.
    fn text(out: String) -> Self {
        Self { out: Some(out), code: exit::PASS }
    }

    /// Nothing more to print (the command printed as it went), with its exit code.
    fn code(code: u8) -> Self {
        Self { out: None, code }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match dispatch(cli.command) {
        Ok(done) => {
            if let Some(out) = done.out {
                print_out(&out);
            }
            ExitCode::from(done.code)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.code())
        }
    }
}

/// Runs one command: every command ends in a `Done` or a `CommandError` that knows its exit code.
fn dispatch(command: Command) -> Result<Done, CommandError> {
    let done = match command {
        Command::Analyze { vehicle, trim, json, controller, delay } => {
            Done::text(analyze(&vehicle, &trim, controller.as_deref(), delay, json)?)
        }
        Command::Check { file, json, lib } => Done::text(check(&file, json, lib)?),
        Command::Bench {
            which: BenchCommand::Realtime { duration_s, clients, aborts, dir, json, agent },
        } => {
            let exe = std::env::current_exe().map_err(|e| CommandError::Environment(e.to_string()))?;
            let dir = dir
                .unwrap_or_else(|| std::env::temp_dir().join(format!("hssv-bench-{}", std::process::id())));
            let b = crate::bench::RealtimeBench { exe, duration_s, clients, aborts, dir, agent };
            Done::text(crate::bench::realtime_cli(&b, json).map_err(CommandError::Environment)?)
        }
        Command::RigEmulator(args) => Done::text(rig_cmd::run(*args)?),
        Command::Agent(args) => {
            agent_cmd::run(&args)?;
            Done::code(exit::PASS)
        }
        Command::Identify(args) => Done::text(identify_cmd::run(&args)?),
        Command::Design(args) => Done::text(design_cmd::run(&args)?),
        Command::Controller { command } => Done::text(controller_cmd::run(command)?),
        Command::Regress(args) => Done::code(regress_cmd::run(&args)?.code),
        Command::Token { command } => {
            use crate::cli::TokenArgs;
            let args = match command {
                TokenCommand::Create { role, name, at } => {
                    TokenArgs::Create { config: at.config, data: at.data, database: at.database, role, name }
                }
                TokenCommand::List { json, at } => {
                    TokenArgs::List { config: at.config, data: at.data, database: at.database, json }
                }
                TokenCommand::Revoke { name, at } => {
                    TokenArgs::Revoke { config: at.config, data: at.data, database: at.database, name }
                }
            };
            Done::text(crate::cli::token(args)?)
        }
        Command::Serve { config, bind, data, database, no_auth } => {
            crate::cli::serve(crate::cli::ServeArgs { config, bind, data, database, no_auth })?;
            Done::code(exit::PASS)
        }
        Command::Submit { file, server, backend, sets, watch, priority, realtime, record } => {
            let args = crate::cli::SubmitArgs {
                file,
                server,
                backend,
                set: sets,
                watch,
                priority,
                realtime,
                record,
            };
            Done::code(crate::cli::submit(args)?)
        }
        Command::Runs { command } => {
            let args = match command {
                RunsCommand::List { server, status, verdict, campaign, scenario, limit, json } => {
                    crate::cli::RunsArgs::List { server, status, verdict, campaign, scenario, limit, json }
                }
                RunsCommand::Show { id, server, json } => crate::cli::RunsArgs::Show { server, id, json },
            };
            Done::text(crate::cli::runs(args)?)
        }
        Command::Run { file, backend, seed, sets, out, record, csv, json } => {
            let args = run_cmd::RunArgs { file, backend, seed, sets, out, csv, record, json };
            let (text, code) = run_cmd::run(&args)?;
            Done { out: Some(text), code }
        }
    };
    Ok(done)
}
