//! One connection's socket as hyper sees it: TCP with a write timeout, and
//! the project's JSON error body on the answers hyper writes by itself.
//!
//! - **Write timeout.** A write (or flush) that makes no progress for
//!   [`Guarded::new`]'s `write_timeout` fails with `TimedOut`, which ends
//!   the connection: a client that stops reading what it is sent (a live
//!   stream, a whole complex) is cut after that long and frees what its
//!   answer held (counted in `lcx_connections_write_timeouts_total`). A client that reads, however slowly, keeps its
//!   connection: every byte taken starts the clock again.
//! - **Hyper's own refusals.** A request hyper cannot parse (a malformed
//!   request line or header: 400; a head over the read buffer or with too
//!   many headers: 431; a target over its limit: 414) is answered by
//!   hyper itself with an empty body, and the connection is closed after
//!   it. Those answers are recognised as the last thing written (they are
//!   the only 400/414/431 without a body: every answer of the router has
//!   one) and replaced by the same status with an `{"error": ...}` body,
//!   counted like the router's refusals under `route="unmatched"`.

use std::io;
use std::pin::Pin;
use std::task::{Context, Poll, ready};
use std::time::Duration;

use lcx_proto::server_api::ErrorBody;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// A socket with a write timeout whose hyper refusals carry JSON bodies.
pub struct Guarded<S> {
    inner: S,
    write_timeout: Duration,
    /// Armed when a write found the socket full; reset by any progress.
    stalled: Option<Pin<Box<tokio::time::Sleep>>>,
    /// A refusal being written in place of hyper's, and how much of it is out.
    replacement: Option<(Vec<u8>, usize)>,
    /// What a 431 of hyper's says (its limits).
    head_limits: HeadLimits,
}

/// The limits behind hyper's own 431, for its message.
#[derive(Clone, Copy, Debug)]
pub struct HeadLimits {
    pub buffer_bytes: usize,
    pub max_headers: usize,
}

impl<S> Guarded<S> {
    pub fn new(inner: S, write_timeout: Duration, head_limits: HeadLimits) -> Self {
        Self {
            inner,
            write_timeout,
            stalled: None,
            replacement: None,
            head_limits,
        }
    }
}

impl<S: AsyncWrite + Unpin> Guarded<S> {
    /// One write to the socket under the write timeout.
    fn write_timed(&mut self, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        match Pin::new(&mut self.inner).poll_write(cx, buf) {
            Poll::Ready(Ok(n)) => {
                if n > 0 {
                    self.stalled = None;
                }
                Poll::Ready(Ok(n))
            }
            Poll::Ready(Err(e)) => Poll::Ready(Err(e)),
            Poll::Pending => self.stall(cx).map(Err),
        }
    }

    /// The socket took nothing: pending until the write timeout, then an error.
    fn stall(&mut self, cx: &mut Context<'_>) -> Poll<io::Error> {
        let timeout = self.write_timeout;
        let sleep = self
            .stalled
            .get_or_insert_with(|| Box::pin(tokio::time::sleep(timeout)));
        ready!(sleep.as_mut().poll(cx));
        metrics::counter!("lcx_connections_write_timeouts_total").increment(1);
        Poll::Ready(io::Error::new(
            io::ErrorKind::TimedOut,
            format!(
                "the client took nothing of its answer for {} s",
                timeout.as_secs_f64()
            ),
        ))
    }

    /// Writes out the rest of a replacement refusal.
    fn drain_replacement(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        while let Some((bytes, at)) = self.replacement.take() {
            if at >= bytes.len() {
                break;
            }
            let written = self.write_timed(cx, &bytes[at..]);
            let at = match written {
                Poll::Ready(Ok(0)) => return Poll::Ready(Err(io::ErrorKind::WriteZero.into())),
                Poll::Ready(Ok(n)) => at + n,
                Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
                Poll::Pending => {
                    self.replacement = Some((bytes, at));
                    return Poll::Pending;
                }
            };
            self.replacement = Some((bytes, at));
        }
        Poll::Ready(Ok(()))
    }
}

impl<S: AsyncRead + Unpin> AsyncRead for Guarded<S> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl<S: AsyncWrite + Unpin> AsyncWrite for Guarded<S> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = &mut *self;
        ready!(this.drain_replacement(cx))?;
        match own_refusal(buf) {
            // what precedes hyper's refusal goes out as it is
            Some((start, _)) if start > 0 => this.write_timed(cx, &buf[..start]),
            Some((_, status)) => {
                this.replacement = Some((json_refusal(status, this.head_limits), 0));
                crate::telemetry::count_unparsed(status);
                Poll::Ready(Ok(buf.len()))
            }
            None => this.write_timed(cx, buf),
        }
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        ready!(self.drain_replacement(cx))?;
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        ready!(self.drain_replacement(cx))?;
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// Where hyper's own bodiless refusal starts in `buf`, if `buf` ends with
/// one, and its status: a status line of 400, 414 or 431 followed only by
/// `content-length: 0`, `date` and `connection: close` headers.
fn own_refusal(buf: &[u8]) -> Option<(usize, u16)> {
    if !buf.ends_with(b"\r\n\r\n") {
        return None;
    }
    let tail_from = buf.len().saturating_sub(256);
    let tail = &buf[tail_from..];
    let at = tail.windows(9).rposition(|w| w == b"HTTP/1.1 ")?;
    let head = std::str::from_utf8(&tail[at..]).ok()?;
    let mut lines = head.trim_end_matches("\r\n").split("\r\n");
    let status: u16 = lines.next()?.get(9..12)?.parse().ok()?;
    if !matches!(status, 400 | 414 | 431) {
        return None;
    }
    let mut empty = false;
    for line in lines {
        let line = line.to_ascii_lowercase();
        if line == "content-length: 0" {
            empty = true;
        } else if !(line.starts_with("date: ") || line == "connection: close") {
            return None;
        }
    }
    empty.then_some((tail_from + at, status))
}

/// The JSON refusal that replaces hyper's bodiless one.
fn json_refusal(status: u16, limits: HeadLimits) -> Vec<u8> {
    let (reason, error) = match status {
        414 => ("URI Too Long", "the request target is too long".to_owned()),
        431 => (
            "Request Header Fields Too Large",
            format!(
                "the request head is over {} bytes or holds over {} headers",
                limits.buffer_bytes, limits.max_headers
            ),
        ),
        _ => (
            "Bad Request",
            "the request is not valid HTTP/1.1 (its request line or a header is malformed)"
                .to_owned(),
        ),
    };
    let body = serde_json::to_string(&ErrorBody { error, code: None })
        .unwrap_or_else(|_| String::from("{}"));
    format!(
        "HTTP/1.1 {status} {reason}\r\ncontent-type: application/json\r\n\
         content-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    )
    .into_bytes()
}

#[cfg(test)]
mod tests {
    use super::own_refusal;

    #[test]
    fn only_bodiless_refusals_at_the_end_are_recognised() {
        let own = b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-length: 0\r\ndate: Sun, 06 Nov 1994 08:49:37 GMT\r\n\r\n";
        assert_eq!(own_refusal(own), Some((0, 431)));
        let mut after = b"HTTP/1.1 200 OK\r\ncontent-length: 2\r\n\r\n{}".to_vec();
        let start = after.len();
        after.extend_from_slice(own);
        assert_eq!(own_refusal(&after), Some((start, 431)));
        let router = b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-type: application/json\r\ncontent-length: 12\r\n\r\n";
        assert_eq!(own_refusal(router), None);
        assert_eq!(
            own_refusal(b"HTTP/1.1 200 OK\r\ncontent-length: 0\r\n\r\n"),
            None
        );
        assert_eq!(
            own_refusal(b"HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\n\r\n"),
            Some((0, 400))
        );
        let closing = b"HTTP/1.1 431 Request Header Fields Too Large\r\nconnection: close\r\ncontent-length: 0\r\ndate: Mon, 21 Dec 2026 19:09:28 GMT\r\n\r\n";
        assert_eq!(own_refusal(closing), Some((0, 431)));
    }
}
