//! What one accepted connection may hold: how long it may take to send a request's head, how
//! long it may sit idle, and how many connections may be open at once. A client that sends half
//! a request line, or opens a connection and says nothing, is cut off after the header timeout;
//! a connection with no request in flight is closed gracefully after the idle timeout; past the
//! connection cap a new connection is closed at once while the open ones are served. The body's
//! own deadline is the REST adapter's (`http::body`), since only it knows a body is expected.
//!
//! The clocks are kept per connection by three cooperating pieces: [`Watched`] wraps the socket
//! and notes the first byte of a request's head; [`track_request`] notes when a request starts
//! (its head is parsed) and, through a guard carried in the answer's body, when its answer has
//! been sent; [`ConnectionState::watch`] sleeps until the next deadline and says what to do.
//! hyper's own HTTP/1 header timeout is off: it also runs while a keep-alive connection waits
//! for its next request, which would make the idle timeout the header timeout.

use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::sync::Notify;

/// "No head is being received" in [`ConnectionState::head_since_ms`].
const NONE: u64 = u64::MAX;

/// What the watchdog decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// A request's head took longer than the header timeout (or the connection said nothing
    /// for that long after it was accepted): close it now.
    Cut,
    /// No request in flight for the idle timeout: shut the connection down gracefully.
    Idle,
}

/// The clocks of one connection, shared by its socket, its requests and its watchdog.
pub struct ConnectionState {
    opened: Instant,
    header_timeout_ms: u64,
    idle_timeout_ms: u64,
    /// Requests whose answers have not yet been sent in full.
    in_flight: AtomicU32,
    /// A request came over HTTP/2: its frames (PINGs, window updates) are not a request's head,
    /// and the idle timeout alone applies between requests.
    http2: AtomicBool,
    /// Milliseconds since `opened` when the current head's first byte arrived, or [`NONE`].
    head_since_ms: AtomicU64,
    /// Milliseconds since `opened` when the last request in flight was answered.
    idle_since_ms: AtomicU64,
    /// Woken when a head starts or the last answer goes out: a deadline may have moved closer.
    changed: Notify,
}

impl ConnectionState {
    /// A connection accepted now. Its first head is due within the header timeout of now.
    pub fn new(header_timeout: Duration, idle_timeout: Duration) -> Arc<Self> {
        Arc::new(Self {
            opened: Instant::now(),
            header_timeout_ms: millis(header_timeout),
            idle_timeout_ms: millis(idle_timeout),
            in_flight: AtomicU32::new(0),
            http2: AtomicBool::new(false),
            head_since_ms: AtomicU64::new(0),
            idle_since_ms: AtomicU64::new(0),
            changed: Notify::new(),
        })
    }

    fn now_ms(&self) -> u64 {
        millis(self.opened.elapsed())
    }

    /// Bytes arrived from the client: with no request in flight they begin a request's head
    /// (over HTTP/1; over HTTP/2 after its first request they may be any frame).
    fn on_read(&self) {
        if self.in_flight.load(Ordering::Relaxed) == 0
            && !self.http2.load(Ordering::Relaxed)
            && self.head_since_ms.load(Ordering::Relaxed) == NONE
        {
            self.head_since_ms.store(self.now_ms(), Ordering::Relaxed);
            self.changed.notify_one();
        }
    }

    /// A request's head has been parsed.
    fn on_request(&self, http2: bool) {
        self.in_flight.fetch_add(1, Ordering::Relaxed);
        self.head_since_ms.store(NONE, Ordering::Relaxed);
        if http2 {
            self.http2.store(true, Ordering::Relaxed);
        }
    }

    /// A request's answer has been sent (or dropped).
    fn on_answered(&self) {
        if self.in_flight.fetch_sub(1, Ordering::Relaxed) == 1 {
            self.head_since_ms.store(NONE, Ordering::Relaxed);
            self.idle_since_ms.store(self.now_ms(), Ordering::Relaxed);
            self.changed.notify_one();
        }
    }

    /// What to do at `now_ms`: a verdict, or how long to wait before asking again.
    fn check(&self, now_ms: u64) -> Result<Verdict, u64> {
        if self.in_flight.load(Ordering::Relaxed) > 0 {
            // A request runs: nothing to time here (the body and the job have their own limits).
            return Err(self.header_timeout_ms.min(self.idle_timeout_ms).max(1));
        }
        let head = self.head_since_ms.load(Ordering::Relaxed);
        if head != NONE {
            let due = head.saturating_add(self.header_timeout_ms);
            return if now_ms >= due {
                Ok(Verdict::Cut)
            } else {
                Err(due - now_ms)
            };
        }
        let due = self
            .idle_since_ms
            .load(Ordering::Relaxed)
            .saturating_add(self.idle_timeout_ms);
        if now_ms >= due {
            Ok(Verdict::Idle)
        } else {
            Err(due - now_ms)
        }
    }

    /// Completes with the first verdict: sleeps until the next deadline, or until a head starts
    /// or the last answer goes out.
    pub async fn watch(&self) -> Verdict {
        loop {
            match self.check(self.now_ms()) {
                Ok(verdict) => return verdict,
                Err(wait_ms) => {
                    tokio::select! {
                        _ = tokio::time::sleep(Duration::from_millis(wait_ms)) => {}
                        _ = self.changed.notified() => {}
                    }
                }
            }
        }
    }
}

fn millis(d: Duration) -> u64 {
    u64::try_from(d.as_millis()).unwrap_or(u64::MAX)
}

/// The socket, with the first byte of each request's head noted in its connection's state.
pub struct Watched<T> {
    inner: T,
    state: Arc<ConnectionState>,
}

impl<T> Watched<T> {
    pub fn new(inner: T, state: Arc<ConnectionState>) -> Self {
        Self { inner, state }
    }
}

impl<T: AsyncRead + Unpin> AsyncRead for Watched<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        let polled = Pin::new(&mut self.inner).poll_read(cx, buf);
        if matches!(polled, Poll::Ready(Ok(()))) && buf.filled().len() > before {
            self.state.on_read();
        }
        polled
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for Watched<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// Counts a request in flight from now until its answer's body has been sent or dropped.
struct InFlight(Arc<ConnectionState>);

impl Drop for InFlight {
    fn drop(&mut self) {
        self.0.on_answered();
    }
}

/// An answer's body that holds its request's [`InFlight`] until it ends.
struct Tracked {
    inner: axum::body::Body,
    _in_flight: InFlight,
}

impl http_body::Body for Tracked {
    type Data = bytes::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

/// Note a request's start in its connection's state, run it, and carry the note in its answer's
/// body until the answer has been sent.
pub async fn track_request<S>(
    state: Arc<ConnectionState>,
    service: S,
    req: axum::http::Request<axum::body::Body>,
) -> Result<axum::http::Response<axum::body::Body>, std::convert::Infallible>
where
    S: tower::Service<
            axum::http::Request<axum::body::Body>,
            Response = axum::http::Response<axum::body::Body>,
            Error = std::convert::Infallible,
        >,
{
    use tower::ServiceExt;
    state.on_request(req.version() == axum::http::Version::HTTP_2);
    let in_flight = InFlight(state);
    let resp = service.oneshot(req).await?;
    Ok(resp.map(|inner| {
        axum::body::Body::new(Tracked {
            inner,
            _in_flight: in_flight,
        })
    }))
}

/// The connection cap: past `max` open connections, new ones are closed at once.
#[derive(Clone)]
pub struct ConnectionLimit(Arc<tokio::sync::Semaphore>);

impl ConnectionLimit {
    pub fn new(max: usize) -> Self {
        Self(Arc::new(tokio::sync::Semaphore::new(max)))
    }

    /// A slot for a new connection, held while it is open; `None` when every slot is taken.
    pub fn try_open(&self) -> Option<tokio::sync::OwnedSemaphorePermit> {
        self.0.clone().try_acquire_owned().ok()
    }
}

/// The process's open-file limit after raising the soft limit to the hard one (what a server
/// with many connections needs); `None` where it cannot be read.
pub fn raise_open_file_limit() -> Option<u64> {
    #[cfg(unix)]
    {
        rlimit::increase_nofile_limit(u64::MAX).ok().or_else(|| {
            rlimit::getrlimit(rlimit::Resource::NOFILE)
                .ok()
                .map(|l| l.0)
        })
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// File descriptors kept for what is not a client connection: the listener, logs, the job
/// pool's threads, a connection accepted and then refused.
pub const RESERVED_FILES: u64 = 64;

/// The default connection cap under an open-file limit of `files`: every descriptor but the
/// reserved ones, at least 16 (and 1,024 when the limit is unknown).
pub fn default_max_connections(files: Option<u64>) -> usize {
    match files {
        Some(n) => usize::try_from(n.saturating_sub(RESERVED_FILES).max(16)).unwrap_or(usize::MAX),
        None => 1024,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(header_ms: u64, idle_ms: u64) -> Arc<ConnectionState> {
        ConnectionState::new(
            Duration::from_millis(header_ms),
            Duration::from_millis(idle_ms),
        )
    }

    #[test]
    fn a_new_connection_owes_its_head_within_the_header_timeout() {
        let s = state(100, 1000);
        assert_eq!(s.check(40), Err(60));
        assert_eq!(s.check(100), Ok(Verdict::Cut));
    }

    #[test]
    fn a_request_in_flight_stops_every_clock_and_its_answer_starts_the_idle_one() {
        let s = state(100, 1000);
        s.on_request(false);
        assert!(
            s.check(5_000).is_err(),
            "nothing is timed while a request runs"
        );
        // The answer goes out at some time t; the idle clock runs from t for 1000 ms.
        s.on_answered();
        let t = s.idle_since_ms.load(Ordering::Relaxed);
        assert_eq!(s.check(t + 999), Err(1));
        assert_eq!(s.check(t + 1000), Ok(Verdict::Idle));
    }

    #[test]
    fn over_http1_the_next_head_is_timed_from_its_first_byte() {
        let s = state(100, 1000);
        s.on_request(false);
        s.on_answered();
        s.on_read();
        let head = s.head_since_ms.load(Ordering::Relaxed);
        assert_ne!(head, NONE);
        assert_eq!(s.check(head + 99), Err(1));
        assert_eq!(s.check(head + 100), Ok(Verdict::Cut));
    }

    #[test]
    fn over_http2_frames_between_requests_are_not_a_head() {
        let s = state(100, 1000);
        s.on_request(true);
        s.on_answered();
        s.on_read();
        assert_eq!(s.head_since_ms.load(Ordering::Relaxed), NONE);
        let t = s.idle_since_ms.load(Ordering::Relaxed);
        assert_eq!(s.check(t + 500), Err(500));
    }

    #[test]
    fn two_requests_in_flight_end_only_with_the_second_answer() {
        let s = state(100, 1000);
        s.on_request(true);
        s.on_request(true);
        s.on_answered();
        assert!(s.check(1_000_000).is_err());
        s.on_answered();
        assert!(s.check(1_000_000).is_ok());
    }

    #[test]
    fn the_default_cap_leaves_reserved_descriptors() {
        assert_eq!(default_max_connections(Some(1024)), 960);
        assert_eq!(default_max_connections(Some(10)), 16);
        assert_eq!(default_max_connections(None), 1024);
    }
}
