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
    },
}

fn analyze(vehicle: &str, trim: &str, json: bool) -> runner::Result<String> {
    let mode = trim.parse()?;
    let analysis = runner::report::Analysis::new(runner::vehicle::Vehicle::load(vehicle)?, mode)?;
    Ok(if json {
        serde_json::to_string_pretty(&analysis.to_json()).expect("a JSON value always serialises")
    } else {
        analysis.to_text()
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Analyze { vehicle, trim, json } => analyze(&vehicle, &trim, json),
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
