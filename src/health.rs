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
