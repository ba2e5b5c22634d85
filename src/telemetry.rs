//! Logs (tracing, text or JSON) and the Prometheus recorder. Both are process-wide: they are
//! installed once, whatever number of servers a process (a test) starts. The jobs know nothing
//! of either: the transports and the pool record what they see.

use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};
use std::sync::OnceLock;
use tracing_subscriber::EnvFilter;

use crate::jobs::{Job, JobError};

/// How log lines are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// One human-readable line an event.
    Text,
    /// One JSON object a line, the span's fields flattened in.
    Json,
}

/// Install the log subscriber (first call wins).
pub fn init_logs(format: LogFormat, filter: &str) {
    let filter = EnvFilter::try_new(filter).unwrap_or_else(|_| EnvFilter::new("info"));
    // Colours only for a terminal: a log file or a collector gets plain text.
    use std::io::IsTerminal;
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stdout().is_terminal())
        .with_target(false);
    let _ = match format {
        LogFormat::Json => builder
            .json()
            .flatten_event(true)
            .with_current_span(true)
            .try_init(),
        LogFormat::Text => builder.try_init(),
    };
}

static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();

/// The process's Prometheus handle, installing the recorder on first use.
pub fn metrics() -> PrometheusHandle {
    HANDLE
        .get_or_init(|| {
            let latency = [
                0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5,
                1.0, 2.5, 5.0, 10.0, 30.0,
            ];
            let sizes = [1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6];
            let recorder = PrometheusBuilder::new()
                .set_buckets_for_metric(Matcher::Suffix("duration_seconds".into()), &latency)
                .and_then(|b| {
                    b.set_buckets_for_metric(Matcher::Full("magtensor_job_samples".into()), &sizes)
                })
                .map(|b| b.build_recorder());
            match recorder {
                Ok(r) => {
                    let handle = r.handle();
                    let _ = metrics::set_global_recorder(r);
                    handle
                }
                Err(_) => PrometheusBuilder::new().build_recorder().handle(),
            }
        })
        .clone()
}

/// Run `job` on `req`; when it succeeds, record the request's size (samples, stations or
/// rotations) in `magtensor_job_samples{job}`.
pub fn run_counted<J: Job, T>(
    req: J::Request,
    job: impl FnOnce(J::Request) -> Result<T, JobError>,
) -> Result<T, JobError> {
    let n = J::size(&req);
    let out = job(req)?;
    record_job_samples(J::NAME, n);
    Ok(out)
}

/// Record the size of a job that ran in `magtensor_job_samples{job}`, `job` its
/// [`Job::NAME`]. Each job's handle is registered the first time it runs, after the recorder is
/// installed, and kept, so that no later request pays for the recorder's lookup of its key.
fn record_job_samples(job: &'static str, n: usize) {
    static HANDLES: OnceLock<std::sync::Mutex<Vec<(&'static str, metrics::Histogram)>>> =
        OnceLock::new();
    let handles = HANDLES.get_or_init(|| {
        metrics();
        std::sync::Mutex::new(Vec::new())
    });
    let mut handles = handles.lock().unwrap_or_else(|e| e.into_inner());
    let h = match handles.iter().position(|(j, _)| *j == job) {
        Some(k) => &handles[k].1,
        None => {
            handles.push((
                job,
                metrics::histogram!("magtensor_job_samples", "job" => job),
            ));
            &handles[handles.len() - 1].1
        }
    };
    h.record(n as f64);
}
