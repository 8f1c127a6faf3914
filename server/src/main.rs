//! The `mluas-server` binary: subcommands over the library.

use std::io::Read;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Co-simulation server for the ML-UAS flying kinematic chain.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate the model at one state: reads a JSON object, prints a JSON object.
    Inspect {
        /// File with the state, or `-` for standard input.
        #[arg(long, value_name = "FILE")]
        state: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Inspect { state } => match inspect(&state) {
            Ok(json) => {
                println!("{json}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("mluas-server inspect: {e}");
                ExitCode::from(2)
            }
        },
    }
}

fn inspect(path: &std::path::Path) -> anyhow::Result<String> {
    let mut text = String::new();
    if path.as_os_str() == "-" {
        std::io::stdin().read_to_string(&mut text)?;
    } else {
        text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    }
    let report = mluas_server::inspect::inspect_json(&text)?;
    Ok(serde_json::to_string(&report)?)
}
