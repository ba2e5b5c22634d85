use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Cross-shaped magnetic tensor gradiometer: dipole localisation and sensor-position calibration.
#[derive(Parser)]
#[command(name = "magtensor", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the paper's Table 1 and Fig 4a/4b/6 summaries side by side with ours.
    Reproduce {
        /// Print the report as JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Reproduce { json } => match magtensor::reproduce::run() {
            Ok(report) if json => match serde_json::to_string_pretty(&report) {
                Ok(s) => {
                    println!("{s}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("magtensor: cannot encode the report: {e}");
                    ExitCode::FAILURE
                }
            },
            Ok(report) => {
                print!("{}", magtensor::reproduce::render_text(&report));
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("magtensor: {e}");
                ExitCode::FAILURE
            }
        },
    }
}
