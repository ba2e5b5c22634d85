//! `magtensor health`: ask a running server's `/healthz` whether it is alive, for a container's
//! `HEALTHCHECK` or an orchestrator's exec probe, which have no curl. One plain HTTP/1.1 GET over
//! a TCP connection, no TLS and no client library: the answer is its status line.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::Duration;

/// Why the server is not healthy, in a line for the probe's log.
#[derive(Debug, thiserror::Error)]
pub enum HealthError {
    #[error("{addr}: cannot resolve the address")]
    Resolve { addr: String },
    #[error("{addr}: {source}")]
    Io {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("{addr}: /healthz answered {status_line:?}")]
    Status {
        addr: SocketAddr,
        status_line: String,
    },
}

/// GET `/healthz` of `addr` (host:port), every step within `timeout`: Ok when the answer's status
/// is 200.
pub fn check(addr: &str, timeout: Duration) -> Result<(), HealthError> {
    let resolved = addr
        .to_socket_addrs()
        .ok()
        .and_then(|mut a| a.next())
        .ok_or_else(|| HealthError::Resolve {
            addr: addr.to_string(),
        })?;
    let io = |source| HealthError::Io {
        addr: resolved,
        source,
    };
    let mut stream = TcpStream::connect_timeout(&resolved, timeout).map_err(io)?;
    stream.set_read_timeout(Some(timeout)).map_err(io)?;
    stream.set_write_timeout(Some(timeout)).map_err(io)?;
    let request = format!("GET /healthz HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    stream.write_all(request.as_bytes()).map_err(io)?;
    // The status line is all that is read: at most a small head.
    let mut head = [0u8; 256];
    let mut n = 0;
    while n < head.len() && !head[..n].contains(&b'\n') {
        match stream.read(&mut head[n..]).map_err(io)? {
            0 => break,
            k => n += k,
        }
    }
    let text = String::from_utf8_lossy(&head[..n]);
    let status_line = text.lines().next().unwrap_or("").to_string();
    let mut parts = status_line.split_whitespace();
    match (parts.next(), parts.next()) {
        (Some(v), Some("200")) if v.starts_with("HTTP/1.") => Ok(()),
        _ => Err(HealthError::Status {
            addr: resolved,
            status_line,
        }),
    }
}

/// Why the gRPC health service did not say SERVING.
#[derive(Debug, thiserror::Error)]
pub enum GrpcHealthError {
    #[error("{addr}: not a host:port ({source})")]
    Address {
        addr: String,
        source: tonic::transport::Error,
    },
    #[error("{addr}: cannot start the client runtime: {source}")]
    Runtime {
        addr: String,
        source: std::io::Error,
    },
    #[error("{addr}: cannot connect: {source}")]
    Connect {
        addr: String,
        source: tonic::transport::Error,
    },
    #[error("{addr}: grpc.health.v1.Health/Check({service:?}) failed: {code:?}: {message}")]
    Call {
        addr: String,
        service: String,
        code: tonic::Code,
        message: String,
    },
    #[error("{addr}: grpc.health.v1.Health/Check({service:?}) answered {answer}")]
    NotServing {
        addr: String,
        service: String,
        answer: String,
    },
}

/// Call `grpc.health.v1.Health/Check` for `service` ("" is the server as a whole) on `addr`
/// (host:port, plaintext HTTP/2), within `timeout`: Ok when the answer is SERVING.
pub fn check_grpc(addr: &str, service: &str, timeout: Duration) -> Result<(), GrpcHealthError> {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};
    let endpoint = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
        .map_err(|source| GrpcHealthError::Address {
            addr: addr.to_string(),
            source,
        })?
        .connect_timeout(timeout)
        .timeout(timeout);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|source| GrpcHealthError::Runtime {
            addr: addr.to_string(),
            source,
        })?;
    runtime.block_on(async {
        let channel = endpoint
            .connect()
            .await
            .map_err(|source| GrpcHealthError::Connect {
                addr: addr.to_string(),
                source,
            })?;
        let answer = HealthClient::new(channel)
            .check(HealthCheckRequest {
                service: service.to_string(),
            })
            .await
            .map_err(|status| GrpcHealthError::Call {
                addr: addr.to_string(),
                service: service.to_string(),
                code: status.code(),
                message: status.message().to_string(),
            })?
            .into_inner();
        match ServingStatus::try_from(answer.status) {
            Ok(ServingStatus::Serving) => Ok(()),
            other => Err(GrpcHealthError::NotServing {
                addr: addr.to_string(),
                service: service.to_string(),
                answer: other
                    .map_or_else(|_| answer.status.to_string(), |s| s.as_str_name().into()),
            }),
        }
    })
}
