//! The `hssv` command line: parses arguments and calls the runner and server.

mod agent_cmd;
mod bench;
mod cli;
mod controller_cmd;
mod design_cmd;
mod docs_cmd;
mod exit;
mod identify_cmd;
mod problem;
mod regress_cmd;
mod rig_cmd;
mod run_cmd;
mod session_cmd;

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
pub(crate) struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Every subcommand takes its own `clap::Args` struct (or a group's `Subcommand` enum), the
/// type its module runs on.
#[derive(Subcommand)]
enum Command {
    /// Trim, linearise and show the modes of a vehicle (docs/model.md §4–§5).
    Analyze(AnalyzeArgs),
    /// Execute every run of a scenario here: metrics, checks and the verdict (exit 0 pass, 1 fail or inconclusive, 2 error).
    Run(run_cmd::RunArgs),
    /// Controller versions on a server and their promotion: list, show, verify, approve, retire.
    #[command(subcommand)]
    Controller(controller_cmd::ControllerCommand),
    /// Tunnel sessions on a server: open, close, note, report (token: HSSV_TOKEN).
    #[command(subcommand)]
    Session(session_cmd::SessionCommand),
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
    Serve(cli::ServeArgs),
    /// Create, list or revoke the server's API tokens (on the data folder; the server may run).
    #[command(subcommand)]
    Token(cli::TokenArgs),
    /// Queue a scenario on a server; with --watch, follow it (exit 0 pass, 1 fail, 2 error).
    Submit(cli::SubmitArgs),
    /// List or show the runs stored on a server.
    #[command(subcommand)]
    Runs(cli::RunsArgs),
    /// Benchmarks that need the whole system (not timed tests).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Compile a scenario script to its plan and validate it; print the plan or the errors.
    Check(CheckArgs),
    /// Print a shell's completion script for hssv (e.g. `hssv completions bash > /etc/bash_completion.d/hssv`).
    Completions(docs_cmd::CompletionsArgs),
    /// Write the man pages of hssv and of every subcommand (hssv.1, hssv-serve.1, …) into a folder.
    Man(docs_cmd::ManArgs),
}

/// `hssv analyze` options.
#[derive(clap::Args)]
struct AnalyzeArgs {
    /// A preset name (e.g. tunnel-scale-2015) or a vehicle TOML file.
    #[arg(long)]
    vehicle: String,
    /// How the trim point is held: free flight or on the tunnel strut.
    #[arg(long, value_enum, default_value_t = model::trim::TrimMode::Supported)]
    trim: model::trim::TrimMode,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// A controller preset (e.g. reference) or JSON file: adds its loop analysis (docs/model.md §10).
    #[arg(long)]
    controller: Option<String>,
    /// The loop delay to analyse at, ms (default: the delay the controller file records it was
    /// designed for, else the simulated loop's 100 ms).
    #[arg(long, value_name = "MS", conflicts_with = "delay")]
    delay_ms: Option<f64>,
    /// The loop delay to analyse at, s (as --delay-ms).
    #[arg(long, value_name = "SECONDS")]
    delay: Option<f64>,
    /// A rig configuration (a rig TOML, as `hssv agent --rig` takes, or a server configuration
    /// with a `[rig]` section): warns when its gate analyses the loop at another delay.
    #[arg(long, value_name = "CONFIG")]
    rig: Option<std::path::PathBuf>,
}

/// `hssv check` options.
#[derive(clap::Args)]
struct CheckArgs {
    /// The scenario (.rhai) file.
    file: std::path::PathBuf,
    /// Print the plan as JSON instead of text; errors too, as a JSON problem on stdout.
    #[arg(long)]
    json: bool,
    /// The scenario library for `import` (default: the nearest `lib/` above the file).
    #[arg(long)]
    lib: Option<std::path::PathBuf>,
    /// Validate against this server's stored vehicles and controllers (`http://HOST:PORT`,
    /// token from HSSV_TOKEN): a vehicle or controller the script names that is not a preset
    /// or a file here is fetched from it, as `hssv regress --server` does.
    #[arg(long, value_name = "URL")]
    server: Option<String>,
}

/// `hssv bench` subcommands.
#[derive(Subcommand)]
enum BenchCommand {
    /// A rig run against `hssv rig-emulator` through `hssv serve` with live clients:
    /// period jitter, overruns, and the operator abort latency end to end; with `--runs`,
    /// the trip rate of short runs at the rig's default limits.
    Realtime(RealtimeArgs),
}

/// `hssv bench realtime` options.
#[derive(clap::Args)]
struct RealtimeArgs {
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
    /// Instead of the timed run: this many short rig runs at the rig's default limits, and
    /// the trip rate, trips by kind, step-start lateness and the machine's load.
    #[arg(long, default_value_t = 0)]
    runs: usize,
    /// Length of each of the `--runs` short runs' timeline, s.
    #[arg(long, default_value_t = 5.0)]
    run_s: f64,
}

/// The longest loop delay `analyze --delay` accepts, s (the delay line is sized from it).
const ANALYZE_DELAY_MAX_S: f64 = 2.0;

/// The delay the pre-run gate of a rig configuration analyses the loop at (its `[gate.loop]
/// delay_s`, docs/model.md §10): from a rig TOML, or the `[rig]` section of a server's.
fn rig_delay_s(path: &std::path::Path) -> model::Result<f64> {
    let shown = path.display().to_string();
    let text =
        std::fs::read_to_string(path).map_err(|source| model::Error::Io { path: shown.clone(), source })?;
    let table: toml::Table =
        toml::from_str(&text).map_err(|e| model::Error::Config(format!("--rig {shown}: {}", e.message())))?;
    let cfg = match table.get("rig") {
        Some(rig) => {
            let text =
                toml::to_string(rig).map_err(|e| model::Error::Config(format!("--rig {shown}: {e}")))?;
            rig::RigConfig::from_toml(&text, &format!("{shown} [rig]"))?
        }
        None => rig::RigConfig::from_toml(&text, &shown)?,
    };
    Ok(cfg.gate.loop_setup.delay_s)
}

fn analyze(args: &AnalyzeArgs) -> model::Result<String> {
    let AnalyzeArgs { vehicle, trim, json, controller, delay_ms, delay, rig } = args;
    let (mode, json, controller) = (*trim, *json, controller.as_deref());
    if let Some(d) = delay.filter(|d| !(d.is_finite() && (0.0..=ANALYZE_DELAY_MAX_S).contains(d))) {
        return Err(model::Error::Config(format!(
            "--delay must be between 0 and {ANALYZE_DELAY_MAX_S} s, got {d}"
        )));
    }
    if let Some(d) = delay_ms.filter(|d| !(d.is_finite() && (0.0..=ANALYZE_DELAY_MAX_S * 1e3).contains(d))) {
        return Err(model::Error::Config(format!(
            "--delay-ms must be between 0 and {} ms, got {d}",
            ANALYZE_DELAY_MAX_S * 1e3
        )));
    }
    let delay = delay.or(delay_ms.map(|ms| ms * 1e-3));
    let rig_delay = rig.as_deref().map(rig_delay_s).transpose()?;
    let vehicle = model::vehicle::Vehicle::load(vehicle)?;
    // An identified servo in the vehicle file is the one the loop analysis uses.
    let mut setup = model::analysis::LoopSetup {
        actuator: vehicle.config.actuator.unwrap_or_default(),
        ..model::analysis::LoopSetup::default()
    };
    let mut analysis = model::report::Analysis::new(vehicle, mode)?;
    let mut warnings = Vec::new();
    let mut delays = None;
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
        if let (Some(d), Some(path)) = (rig_delay.filter(|d| differs(*d)), rig) {
            warnings.push(format!(
                "analysed at {} s, but the rig's gate ({}) analyses the loop at {d} s ([gate.loop] delay_s)",
                setup.delay_s,
                path.display()
            ));
        }
        delays = Some(serde_json::json!({
            "analysed_s": setup.delay_s,
            "design_s": design,
            "simulated_s": flown,
            "rig_s": rig_delay,
        }));
        analysis = analysis.with_controller(&c, &setup)?;
    }
    Ok(if json {
        let mut v = analysis.to_json();
        if let Some(o) = v.as_object_mut() {
            o.insert("warnings".into(), serde_json::json!(warnings));
            if let Some(d) = delays {
                o.insert("delays".into(), d);
            }
        }
        serde_json::to_string_pretty(&v).expect("a JSON value always serialises")
    } else {
        let lines: Vec<String> = warnings.iter().map(|w| format!("warning: {w}\n")).collect();
        format!("{}{}", lines.concat(), analysis.to_text())
    })
}

fn check(args: &CheckArgs) -> Result<String, problem::Failure> {
    let file = &args.file;
    let options = scenario::ScenarioOptions { lib_dir: args.lib.clone(), ..Default::default() };
    let compiled = scenario::compile_file(file, &options).map_err(|e| problem::Failure::in_file(file, e))?;
    for line in &compiled.log {
        eprintln!("script: {line}");
    }
    let mut plan = compiled.plan;
    let limits = plan::PlanLimits::default();
    let named = (plan.config.vehicle.clone(), plan.config.controller.clone());
    // A vehicle or controller stored on a server is validated with its file from there.
    let fetched = match &args.server {
        Some(url) => {
            let dir = std::env::temp_dir().join(format!("hssv-check-{}", std::process::id()));
            std::fs::create_dir_all(&dir)
                .map_err(|e| CommandError::Environment(format!("{}: {e}", dir.display())))?;
            let models = server::suite::remote::Remote::connect(url)
                .and_then(|r| r.local_models(&named.0, &named.1, &dir))
                .map_err(CommandError::from);
            let (vehicle, controller) = models.inspect_err(|_| {
                let _ = std::fs::remove_dir_all(&dir);
            })?;
            plan.config.vehicle = vehicle;
            plan.config.controller = controller;
            Some(dir)
        }
        None => None,
    };
    let validated = plan.validate(&limits).map_err(|e| {
        let mut f = problem::Failure::limits(file, &plan, &limits, e);
        let unknown: Vec<String> = [
            model::vehicle::VehicleConfig::load(&named.0).is_err().then(|| format!("vehicle '{}'", named.0)),
            model::controller::Controller::load(&named.1)
                .is_err()
                .then(|| format!("controller '{}'", named.1)),
        ]
        .into_iter()
        .flatten()
        .collect();
        if fetched.is_none() && !unknown.is_empty() {
            f.error = CommandError::Input(format!(
                "{}\n  {} {} neither a preset nor a file here; if stored on a server, check the \
                 script against it: hssv check {} --server URL",
                f.error,
                unknown.join(" and "),
                if unknown.len() > 1 { "are" } else { "is" },
                file.display()
            ));
        }
        f
    });
    if let Some(dir) = fetched {
        let _ = std::fs::remove_dir_all(dir);
    }
    validated?;
    // The plan as written: the names the server resolves, not this side's copies of the files.
    (plan.config.vehicle, plan.config.controller) = named;
    Ok(if args.json { plan.to_json() } else { plan.summary() })
}

/// `check`: the plan, or with `--json` its errors as a problem on stdout.
fn check_cmd(args: &CheckArgs) -> Result<Done, CommandError> {
    json_errors(args.json, || check(args).map(Done::text))
}

/// With `json`, a failure prints the API's problem on stdout (and its message on stderr)
/// and exits with its code; without, it is the command's error as usual.
fn json_errors(json: bool, f: impl FnOnce() -> Result<Done, problem::Failure>) -> Result<Done, CommandError> {
    match f() {
        Ok(done) => Ok(done),
        Err(failure) if json => {
            eprintln!("error: {}", failure.error);
            Ok(Done { out: Some(failure.to_json()), code: failure.error.code() })
        }
        Err(failure) => Err(failure.error),
    }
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
        Command::Analyze(args) => Done::text(analyze(&args)?),
        Command::Check(args) => check_cmd(&args)?,
        Command::Bench(BenchCommand::Realtime(a)) => {
            let exe = std::env::current_exe().map_err(|e| CommandError::Environment(e.to_string()))?;
            let dir = a
                .dir
                .unwrap_or_else(|| std::env::temp_dir().join(format!("hssv-bench-{}", std::process::id())));
            let b = bench::RealtimeBench {
                exe,
                duration_s: a.duration_s,
                clients: a.clients,
                aborts: a.aborts,
                dir,
                agent: a.agent,
                runs: a.runs,
                run_s: a.run_s,
            };
            Done::text(bench::realtime_cli(&b, a.json).map_err(CommandError::Environment)?)
        }
        Command::RigEmulator(args) => Done::text(rig_cmd::run(*args)?),
        Command::Agent(args) => {
            agent_cmd::run(&args)?;
            Done::code(exit::PASS)
        }
        Command::Identify(args) => Done::text(identify_cmd::run(&args)?),
        Command::Design(args) => Done::text(design_cmd::run(&args)?),
        Command::Controller(command) => Done::text(controller_cmd::run(command)?),
        Command::Session(command) => Done::text(session_cmd::run(command)?),
        Command::Regress(args) => Done::code(regress_cmd::run(&args)?.code),
        Command::Token(args) => Done::text(crate::cli::token(args)?),
        Command::Serve(args) => {
            crate::cli::serve(args)?;
            Done::code(exit::PASS)
        }
        Command::Submit(args) => Done::code(crate::cli::submit(args)?),
        Command::Runs(args) => Done::text(crate::cli::runs(args)?),
        Command::Run(args) => json_errors(args.json, || {
            let (text, code) = run_cmd::run(&args)?;
            Ok(Done { out: Some(text), code })
        })?,
        Command::Completions(args) => Done::text(docs_cmd::completions(&args)),
        Command::Man(args) => Done::text(docs_cmd::man(&args)?),
    };
    Ok(done)
}
