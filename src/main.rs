//! The `hssv` command line: parses arguments and calls the runner and server.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "hssv", version, about = "Hybrid simulation of a supercavitating vehicle's pitch control")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Trim, linearise and show the modes of a vehicle (spec §4–§5).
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
        /// A controller preset (e.g. reference) or JSON file: adds its loop analysis (spec §10).
        #[arg(long)]
        controller: Option<String>,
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

fn analyze(vehicle: &str, trim: &str, controller: Option<&str>, json: bool) -> runner::Result<String> {
    let mode = trim.parse()?;
    let mut analysis = runner::report::Analysis::new(runner::vehicle::Vehicle::load(vehicle)?, mode)?;
    if let Some(c) = controller {
        let c = runner::controller::Controller::load(c)?;
        analysis = analysis.with_controller(&c, &runner::analysis::LoopSetup::default())?;
    }
    Ok(if json {
        serde_json::to_string_pretty(&analysis.to_json()).expect("a JSON value always serialises")
    } else {
        analysis.to_text()
    })
}

fn check(file: &std::path::Path, json: bool, lib: Option<std::path::PathBuf>) -> runner::Result<String> {
    let options = runner::scenario::ScenarioOptions { lib_dir: lib, ..Default::default() };
    let in_file = |e: runner::Error| runner::Error::Config(format!("{}: {e}", file.display()));
    let compiled = runner::scenario::compile_file(file, &options).map_err(in_file)?;
    for line in &compiled.log {
        eprintln!("script: {line}");
    }
    let plan = compiled.plan;
    plan.validate(&runner::plan::PlanLimits::default()).map_err(in_file)?;
    Ok(if json { plan.to_json() } else { plan.summary() })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Analyze { vehicle, trim, json, controller } => {
            analyze(&vehicle, &trim, controller.as_deref(), json)
        }
        Command::Check { file, json, lib } => check(&file, json, lib),
    };
    match result {
        Ok(out) => {
            println!("{out}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
