use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use magtensor::cli::{CliJob, Failure};
use magtensor::config::ServeConfig;
use magtensor::wire::{FromProto, ToProto};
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
        /// Also write the paper's Fig 4a, 4b, 5 and 6 beside ours as SVG files into DIR.
        #[arg(long, value_name = "DIR")]
        plots: Option<std::path::PathBuf>,
    },
    /// Print the OpenAPI document (what openapi/openapi.json holds).
    Openapi,
    /// Exit 0 when a running server's /healthz answers 200 (for a container HEALTHCHECK), or
    /// with --grpc when its gRPC health service answers SERVING.
    Health {
        /// The server's address, host:port.
        #[arg(long, env = "MAGTENSOR_LISTEN", default_value = "127.0.0.1:8080")]
        addr: String,
        /// Seconds to wait for the connection and for the answer.
        #[arg(long, default_value_t = 2.0)]
        timeout: f64,
        /// Ask grpc.health.v1.Health/Check instead of /healthz.
        #[arg(long)]
        grpc: bool,
        /// With --grpc: the service to ask about ("" is the whole server).
        #[arg(long, default_value = "", requires = "grpc")]
        service: String,
    },
}

fn main() -> ExitCode {
    // The jobs' subcommands come from the registry (`cli::CliJob`); the rest are the service's.
    let matches = Cli::command().subcommands(subcommands()).get_matches();
    if let Some((name, sub)) = matches.subcommand()
        && let Some(ran) = run_subcommand(name, sub)
    {
        return batch(ran);
    }
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    match cli.command {
        Command::Serve(config) => serve(config),
        Command::Reproduce { json, plots } => reproduce(json, plots.as_deref()),
        Command::Openapi => {
            println!("{}", magtensor::http::openapi_json());
            ExitCode::SUCCESS
        }
        Command::Health {
            addr,
            timeout,
            grpc,
            service,
        } => health(&addr, timeout, grpc.then_some(service.as_str())),
    }
}

/// The server allocates with jemalloc, one arena, and keeps the pages it frees until the job pool
/// goes idle, then gives them back (`release_free_memory`). Measured on the 100,000-sample jobs
/// (BENCHMARKS.md): glibc's malloc with its arena per thread kept a job decoded on one thread
/// and encoded on another resident in both (peak 6.4× the JSON body); with one arena it
/// serialised small requests on its lock (34 µs of server CPU per one-sample request, 25 µs
/// with jemalloc); jemalloc's default decay returned a job's pages while the next job was
/// faulting them back in (516,000 page faults in one `loadgen bulk`, 43,000 without decay).
/// `_RJEM_MALLOC_CONF` in the environment overrides these options.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

/// jemalloc reads this C string (`const char *malloc_conf`, prefixed `_rjem_`) when it starts.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[unsafe(export_name = "_rjem_malloc_conf")]
#[used]
static MALLOC_CONF: &[u8; 46] = b"narenas:1,dirty_decay_ms:-1,muzzy_decay_ms:-1\0";

/// Return every arena's free pages to the system (mallctl `arena.<MALLCTL_ARENAS_ALL>.purge`).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn release_free_memory() {
    // SAFETY: a NUL-terminated name, and no old or new value: the mallctl contract for a
    // void command.
    let rc = unsafe {
        tikv_jemalloc_sys::mallctl(
            c"arena.4096.purge".as_ptr(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            0,
        )
    };
    if rc != 0 {
        tracing::warn!(rc, "jemalloc purge failed");
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn release_free_memory() {}

/// A batch job's outcome as the exit status: the reason on stderr.
fn batch(result: Result<(), magtensor::cli::Failure>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("{}", f.message);
            ExitCode::from(f.code)
        }
    }
}

/// `grpc_service`: None asks /healthz, Some(name) the gRPC health service about `name`.
fn health(addr: &str, timeout: f64, grpc_service: Option<&str>) -> ExitCode {
    let timeout = if timeout.is_finite() && timeout > 0.0 {
        std::time::Duration::from_secs_f64(timeout.min(3600.0))
    } else {
        eprintln!("--timeout must be a number of seconds > 0");
        return ExitCode::from(2);
    };
    let result = match grpc_service {
        None => magtensor::health::check(addr, timeout).map_err(|e| e.to_string()),
        Some(service) => {
            magtensor::health::check_grpc(addr, service, timeout).map_err(|e| e.to_string())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("unhealthy: {e}");
            ExitCode::FAILURE
        }
    }
}

fn serve(config: ServeConfig) -> ExitCode {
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
            Ok(a) => a.on_idle(release_free_memory),
            Err(e) => {
                eprintln!("magtensor: {e}");
                return ExitCode::FAILURE;
            }
        };
        match app.local_addr() {
            Ok(addr) => {
                let budget = app.budget().limit();
                // No limit is written as none rather than 2⁶⁴ − 1.
                let max_inflight_bytes = match budget {
                    usize::MAX => "none".to_string(),
                    n => n.to_string(),
                };
                tracing::info!(%addr, %max_inflight_bytes, "listening (REST and gRPC)")
            }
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

fn reproduce(json: bool, plots: Option<&std::path::Path>) -> ExitCode {
    let report = match magtensor::reproduce::run() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("magtensor: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Some(dir) = plots {
        let figures = match magtensor::reproduce::plots(&report) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("magtensor: the figures: {e}");
                return ExitCode::FAILURE;
            }
        };
        if let Err(e) = std::fs::create_dir_all(dir) {
            eprintln!("magtensor: {}: {e}", dir.display());
            return ExitCode::from(2);
        }
        for (name, svg) in figures {
            let path = dir.join(name);
            if let Err(e) = std::fs::write(&path, svg) {
                eprintln!("magtensor: {}: {e}", path.display());
                return ExitCode::from(2);
            }
            eprintln!("wrote {}", path.display());
        }
    }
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

/// Every job's subcommand, in the registry's order.
fn subcommands() -> Vec<clap::Command> {
    struct Commands(Vec<clap::Command>);
    impl magtensor::registry::Visit for Commands {
        fn job<J>(&mut self)
        where
            J: CliJob,
            J::Request: FromProto,
            J::Answer: ToProto,
        {
            // The flags' struct's own doc would be its about: the job's is set after them.
            let c = <J::Args as clap::Args>::augment_args(clap::Command::new(J::NAME));
            self.0.push(c.about(J::ABOUT));
        }
        fn stream<S>(&mut self) {}
    }
    let mut c = Commands(Vec::new());
    magtensor::registry::visit(&mut c);
    c.0
}

/// Run the job subcommand `name` with its `matches`; `None` when no job has that name.
fn run_subcommand(name: &str, matches: &clap::ArgMatches) -> Option<Result<(), Failure>> {
    struct Run<'a> {
        name: &'a str,
        matches: &'a clap::ArgMatches,
        ran: Option<Result<(), Failure>>,
    }
    impl magtensor::registry::Visit for Run<'_> {
        fn job<J>(&mut self)
        where
            J: CliJob,
            J::Request: FromProto,
            J::Answer: ToProto,
        {
            if self.ran.is_some() || J::NAME != self.name {
                return;
            }
            // A flag clap cannot read is a usage error, printed and exited as clap does.
            let args = match <J::Args as clap::FromArgMatches>::from_arg_matches(self.matches) {
                Ok(args) => args,
                Err(e) => e.exit(),
            };
            self.ran = Some(<J as CliJob>::run(&args));
        }
        fn stream<S>(&mut self) {}
    }
    let mut run = Run {
        name,
        matches,
        ran: None,
    };
    magtensor::registry::visit(&mut run);
    run.ran
}
