//! The service's configuration: every option is a command-line flag with an environment
//! variable, read and validated here, once, before anything starts.

use clap::Args;
use std::net::SocketAddr;
use std::time::Duration;

use crate::jobs::Limits;
use crate::telemetry::LogFormat;

/// `magtensor serve` options.
#[derive(Debug, Clone, Args)]
pub struct ServeConfig {
    /// Address to listen on, REST (HTTP/1.1 and h2c) and gRPC together.
    #[arg(long, env = "MAGTENSOR_LISTEN", default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// Job worker threads; 0 means one per core.
    #[arg(long, env = "MAGTENSOR_WORKERS", default_value_t = 0)]
    pub workers: usize,
    /// Jobs running or waiting at once; more are refused with 503 / RESOURCE_EXHAUSTED.
    #[arg(long, env = "MAGTENSOR_MAX_JOBS", default_value_t = 64)]
    pub max_jobs: usize,
    #[command(flatten)]
    pub limits: LimitConfig,
    /// Bytes the jobs admitted may hold at once (their bodies, what they make of them and
    /// their answers, as each job's measured hold per byte says); a request past it is refused
    /// with 503 / RESOURCE_EXHAUSTED, before its body is read where its length is known.
    /// Default: three quarters of the cgroup's memory limit, when there is one; else none.
    #[arg(long, env = "MAGTENSOR_MAX_INFLIGHT_BYTES")]
    pub max_inflight_bytes: Option<usize>,
    /// Time limit of one request, seconds.
    #[arg(long, env = "MAGTENSOR_REQUEST_TIMEOUT", default_value_t = 30.0)]
    pub request_timeout: f64,
    /// Seconds between SIGTERM and closing the listener: `/readyz` answers 503 at once and
    /// requests are served as usual meanwhile, so that a load balancer stops routing here
    /// before the port closes. Then in-flight requests finish.
    #[arg(long, env = "MAGTENSOR_SHUTDOWN_DELAY", default_value_t = 0.0)]
    pub shutdown_delay: f64,
    #[command(flatten)]
    pub connections: ConnectionConfig,
    /// Log format.
    #[arg(long, env = "MAGTENSOR_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// Log filter (tracing's EnvFilter syntax).
    #[arg(long, env = "MAGTENSOR_LOG", default_value = "info")]
    pub log: String,
}

impl ServeConfig {
    /// The defaults, listening on `listen` (tests bind 127.0.0.1:0).
    pub fn with_listen(listen: SocketAddr) -> Self {
        Self {
            listen,
            workers: 0,
            max_jobs: 64,
            limits: LimitConfig::default(),
            max_inflight_bytes: None,
            request_timeout: 30.0,
            shutdown_delay: 0.0,
            connections: ConnectionConfig::default(),
            log_format: LogFormat::Text,
            log: "info".into(),
        }
    }

    /// Check every value; a bad one stops start-up with a message naming it.
    pub fn validate(&self) -> Result<(), String> {
        if self.max_jobs == 0 {
            return Err("--max-jobs must be at least 1".into());
        }
        self.limits.validate()?;
        if self.max_inflight_bytes == Some(0) {
            return Err("--max-inflight-bytes must be at least 1".into());
        }
        if !(self.request_timeout.is_finite()
            && self.request_timeout > 0.0
            && self.request_timeout <= 86_400.0)
        {
            return Err("--request-timeout must be a number of seconds in (0, 86400]".into());
        }
        if !(self.shutdown_delay.is_finite() && (0.0..=3600.0).contains(&self.shutdown_delay)) {
            return Err("--shutdown-delay must be a number of seconds in [0, 3600]".into());
        }
        self.connections.validate()
    }

    pub fn limits(&self) -> Limits {
        self.limits.limits()
    }

    pub fn timeout(&self) -> Duration {
        Duration::from_secs_f64(self.request_timeout)
    }

    /// The bytes the jobs admitted may hold: `--max-inflight-bytes`, else three quarters of
    /// the cgroup's memory limit ([`cgroup_memory_limit`]), else none (`usize::MAX`).
    pub fn inflight_bytes(&self) -> usize {
        self.max_inflight_bytes
            .or_else(|| cgroup_memory_limit().map(|l| l / 4 * 3))
            .unwrap_or(usize::MAX)
    }
}

/// The memory limit of this process's cgroup, bytes: cgroup v2's `memory.max`, else v1's
/// `memory.limit_in_bytes`, of the cgroup `/proc/self/cgroup` names (in a container, whose
/// cgroup namespace shows it as `/`, the mount's own); `None` when there is no limit (`max`,
/// or v1's "unlimited", a number near 2⁶³) or no cgroup file to read.
pub fn cgroup_memory_limit() -> Option<usize> {
    let own = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    let mut files = Vec::new();
    for line in own.lines() {
        let mut parts = line.splitn(3, ':');
        let (_, controllers, path) = (parts.next(), parts.next(), parts.next());
        let (Some(controllers), Some(path)) = (controllers, path) else {
            continue;
        };
        if controllers.is_empty() {
            files.push(format!("/sys/fs/cgroup{path}/memory.max"));
            files.push(format!("/sys/fs/cgroup/unified{path}/memory.max"));
        } else if controllers.split(',').any(|c| c == "memory") {
            files.push(format!("/sys/fs/cgroup/memory{path}/memory.limit_in_bytes"));
        }
    }
    files.push("/sys/fs/cgroup/memory.max".into());
    files.push("/sys/fs/cgroup/memory/memory.limit_in_bytes".into());
    files
        .iter()
        .filter_map(|f| std::fs::read_to_string(f).ok())
        .find_map(|text| parse_memory_limit(&text))
}

/// A cgroup memory limit's text as bytes (`None`: `max` or no real limit).
fn parse_memory_limit(text: &str) -> Option<usize> {
    let n: u64 = text.trim().parse().ok()?;
    // cgroup v1 writes "no limit" as the largest page-aligned i64.
    (n < 1 << 60)
        .then_some(n)
        .and_then(|n| usize::try_from(n).ok())
}

/// What one connection may hold, and how many may be open: the defences against clients that
/// hold a replica's sockets without sending requests (`crate::connection`).
#[derive(Debug, Clone, Args)]
pub struct ConnectionConfig {
    /// Seconds a client has to send a request's head (request line and headers), from its
    /// first byte, or from the connection's opening for its first request; past it the
    /// connection is closed.
    #[arg(long, env = "MAGTENSOR_HEADER_TIMEOUT", default_value_t = 10.0)]
    pub header_timeout: f64,
    /// Seconds a client has to send a REST request's whole body once its head is in; past it
    /// the answer is 408 and the connection is closed.
    #[arg(long, env = "MAGTENSOR_BODY_TIMEOUT", default_value_t = 30.0)]
    pub body_timeout: f64,
    /// Seconds a keep-alive connection may stay open with no request in flight; then it is
    /// closed gracefully (HTTP/2: GOAWAY).
    #[arg(long, env = "MAGTENSOR_IDLE_TIMEOUT", default_value_t = 60.0)]
    pub idle_timeout: f64,
    /// Most connections open at once; past it a new connection is closed at once while the
    /// open ones are served. Default: the open-file limit (raised to its hard limit at start)
    /// less 64 descriptors kept for the server itself.
    #[arg(long, env = "MAGTENSOR_MAX_CONNECTIONS")]
    pub max_connections: Option<usize>,
    /// Most HTTP/2 streams (gRPC calls, REST requests) open at once on one connection.
    #[arg(long, env = "MAGTENSOR_H2_MAX_STREAMS", default_value_t = 256)]
    pub h2_max_streams: u32,
    /// Seconds between HTTP/2 keep-alive PINGs to a quiet connection; a peer that does not
    /// answer one within as long again is disconnected. 0 turns the pings off.
    #[arg(long, env = "MAGTENSOR_H2_KEEPALIVE", default_value_t = 30.0)]
    pub h2_keepalive: f64,
}

impl Default for ConnectionConfig {
    fn default() -> Self {
        Self {
            header_timeout: 10.0,
            body_timeout: 30.0,
            idle_timeout: 60.0,
            max_connections: None,
            h2_max_streams: 256,
            h2_keepalive: 30.0,
        }
    }
}

/// `x` is a number of seconds in (0, 86400].
fn positive_seconds(x: f64) -> bool {
    x.is_finite() && x > 0.0 && x <= 86_400.0
}

impl ConnectionConfig {
    /// Check every value; a bad one is refused with a message naming its flag.
    pub fn validate(&self) -> Result<(), String> {
        for (flag, x) in [
            ("--header-timeout", self.header_timeout),
            ("--body-timeout", self.body_timeout),
            ("--idle-timeout", self.idle_timeout),
        ] {
            if !positive_seconds(x) {
                return Err(format!("{flag} must be a number of seconds in (0, 86400]"));
            }
        }
        if !(self.h2_keepalive == 0.0 || positive_seconds(self.h2_keepalive)) {
            return Err(
                "--h2-keepalive must be 0 (off) or a number of seconds in (0, 86400]".into(),
            );
        }
        if self.max_connections == Some(0) {
            return Err("--max-connections must be at least 1".into());
        }
        if self.h2_max_streams == 0 {
            return Err("--h2-max-streams must be at least 1".into());
        }
        Ok(())
    }

    pub fn header_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.header_timeout)
    }

    pub fn body_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.body_timeout)
    }

    pub fn idle_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.idle_timeout)
    }

    /// The keep-alive PING interval, `None` when off.
    pub fn h2_keepalive(&self) -> Option<Duration> {
        (self.h2_keepalive > 0.0).then(|| Duration::from_secs_f64(self.h2_keepalive))
    }
}

/// What one request may ask for: the same flags, variables and defaults for `magtensor serve`
/// and for the batch commands on files.
#[derive(Debug, Clone, Args)]
pub struct LimitConfig {
    /// Largest request body (REST), message (gRPC) or JSON input file, bytes.
    #[arg(long, env = "MAGTENSOR_MAX_BODY_BYTES", default_value_t = 64 * 1024 * 1024)]
    pub max_body_bytes: usize,
    /// Most samples of a localize job (a CSV chunk), or stations/points of a simulate job.
    #[arg(long, env = "MAGTENSOR_MAX_SAMPLES", default_value_t = 1_000_000)]
    pub max_samples: usize,
    /// Most rotations of a calibrate job.
    #[arg(long, env = "MAGTENSOR_MAX_ROTATIONS", default_value_t = 10_000)]
    pub max_rotations: usize,
    /// Most samples of a joint fit.
    #[arg(long, env = "MAGTENSOR_MAX_JOINT_SAMPLES", default_value_t = 200_000)]
    pub max_joint_samples: usize,
}

impl Default for LimitConfig {
    fn default() -> Self {
        let l = Limits::default();
        Self {
            max_body_bytes: 64 * 1024 * 1024,
            max_samples: l.max_samples,
            max_rotations: l.max_rotations,
            max_joint_samples: l.max_joint_samples,
        }
    }
}

impl LimitConfig {
    /// Check every limit; a bad one is refused with a message naming its flag.
    pub fn validate(&self) -> Result<(), String> {
        if self.max_body_bytes < 1024 {
            return Err("--max-body-bytes must be at least 1024".into());
        }
        if self.max_samples == 0 || self.max_rotations < 2 || self.max_joint_samples == 0 {
            return Err(
                "--max-samples and --max-joint-samples must be >= 1, --max-rotations >= 2".into(),
            );
        }
        Ok(())
    }

    /// The job limits (the body limit is the transport's).
    pub fn limits(&self) -> Limits {
        Limits {
            max_samples: self.max_samples,
            max_rotations: self.max_rotations,
            max_joint_samples: self.max_joint_samples,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cgroup_limit_is_read_as_bytes_and_no_limit_as_none() {
        assert_eq!(parse_memory_limit("536870912\n"), Some(512 << 20));
        assert_eq!(parse_memory_limit("max\n"), None);
        assert_eq!(parse_memory_limit("9223372036854771712\n"), None);
        assert_eq!(parse_memory_limit(""), None);
        let mut c = ServeConfig::with_listen("127.0.0.1:0".parse().unwrap());
        c.max_inflight_bytes = Some(3 << 20);
        assert_eq!(c.inflight_bytes(), 3 << 20);
    }
}
