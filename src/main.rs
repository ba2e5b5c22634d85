use clap::{Parser, Subcommand};
use magtensor::config::ServeConfig;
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
    /// Serve REST (JSON and protobuf) and gRPC on one port.
    Serve(ServeConfig),
    /// Print the paper's Table 1 and Fig 4a/4b/6 summaries side by side with ours.
    Reproduce {
        /// Print the report as JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Print the OpenAPI document (what openapi/openapi.json holds).
    Openapi,
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Serve(config) => serve(config),
        Command::Reproduce { json } => reproduce(json),
        Command::Openapi => {
            println!("{}", magtensor::http::openapi_json());
            ExitCode::SUCCESS
        }
    }
}

/// glibc gives each thread a malloc arena of its own and keeps what is freed in it, so a 30 MB job
/// decoded on one thread and encoded on another leaves memory resident in both: peak RSS was 6.4×
/// the JSON body of a 100,000-sample job with the default, 2.8× with one arena, at the same speed
/// (BENCHMARKS.md). One arena, unless `MALLOC_ARENA_MAX` asks for another number.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn one_malloc_arena() {
    if std::env::var_os("MALLOC_ARENA_MAX").is_none() {
        // SAFETY: mallopt only sets an allocator parameter, and no other thread exists yet.
        unsafe {
            libc::mallopt(libc::M_ARENA_MAX, 1);
        }
    }
}

fn serve(config: ServeConfig) -> ExitCode {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    one_malloc_arena();
    magtensor::telemetry::init_logs(config.log_format, &config.log);
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("magtensor: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    runtime.block_on(async {
        let app = match magtensor::startup::Application::build(&config).await {
            Ok(a) => a,
            Err(e) => {
                eprintln!("magtensor: {e}");
                return ExitCode::FAILURE;
            }
        };
        match app.local_addr() {
            Ok(addr) => tracing::info!(%addr, "listening (REST and gRPC)"),
            Err(e) => tracing::warn!("cannot read the bound address: {e}"),
        }
        match app.run_until(magtensor::startup::shutdown_signal()).await {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("magtensor: server error: {e}");
                ExitCode::FAILURE
            }
        }
    })
}

fn reproduce(json: bool) -> ExitCode {
    let report = match magtensor::reproduce::run() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("magtensor: {e}");
            return ExitCode::FAILURE;
        }
    };
    if json {
        match serde_json::to_string_pretty(&report) {
            Ok(s) => println!("{s}"),
            Err(e) => {
                eprintln!("magtensor: cannot encode the report: {e}");
                return ExitCode::FAILURE;
            }
        }
    } else {
        print!("{}", magtensor::reproduce::render_text(&report));
    }
    ExitCode::SUCCESS
}
