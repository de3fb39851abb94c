//! A blocking `GET /healthz` with nothing but `std`: what a container's
//! health check runs (`lcx-server --health-check`), where an image has no
//! curl or shell.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

/// Why a probe failed.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    #[error("cannot reach {addr}")]
    Connect {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("no answer from {addr}")]
    Exchange {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("{addr} answered {status_line:?}, not 200")]
    Status {
        addr: SocketAddr,
        status_line: String,
    },
}

/// `GET path` on `addr` over HTTP/1.0; Ok when the answer's status is 200.
/// An unspecified listen address (0.0.0.0, ::) is probed on loopback.
pub fn probe(addr: SocketAddr, path: &str, timeout: Duration) -> Result<(), ProbeError> {
    let mut target = addr;
    if target.ip().is_unspecified() {
        target.set_ip(match addr {
            SocketAddr::V4(_) => std::net::Ipv4Addr::LOCALHOST.into(),
            SocketAddr::V6(_) => std::net::Ipv6Addr::LOCALHOST.into(),
        });
    }
    let exchange = |source| ProbeError::Exchange {
        addr: target,
        source,
    };
    let mut stream =
        TcpStream::connect_timeout(&target, timeout).map_err(|source| ProbeError::Connect {
            addr: target,
            source,
        })?;
    stream.set_read_timeout(Some(timeout)).map_err(exchange)?;
    stream.set_write_timeout(Some(timeout)).map_err(exchange)?;
    // one write: `write!` on a socket would send the request in pieces
    let request = format!("GET {path} HTTP/1.0\r\nHost: {target}\r\n\r\n");
    stream.write_all(request.as_bytes()).map_err(exchange)?;
    // The status line is all that matters; 256 bytes hold it.
    let mut head = [0u8; 256];
    let mut read = 0;
    while read < head.len() {
        let n = stream.read(&mut head[read..]).map_err(exchange)?;
        if n == 0 || head[..read + n].contains(&b'\n') {
            read += n;
            break;
        }
        read += n;
    }
    let text = String::from_utf8_lossy(&head[..read]);
    let status_line = text.lines().next().unwrap_or_default().trim().to_owned();
    if status_line.split_whitespace().nth(1) == Some("200") {
        Ok(())
    } else {
        Err(ProbeError::Status {
            addr: target,
            status_line,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    fn answer_once(reply: &'static [u8]) -> SocketAddr {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        std::thread::spawn(move || {
            let (mut s, _) = listener.accept().unwrap();
            // the whole request head first: closing with unread bytes would
            // reset the connection before the probe reads the answer
            let mut head = Vec::new();
            let mut buf = [0u8; 512];
            while !head.windows(4).any(|w| w == b"\r\n\r\n") {
                match s.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => head.extend_from_slice(&buf[..n]),
                }
            }
            let _ = s.write_all(reply);
            let _ = s.shutdown(std::net::Shutdown::Write);
            let _ = s.read(&mut buf);
        });
        addr
    }

    #[test]
    fn a_200_passes_and_anything_else_fails_with_the_status_line() {
        let ok = answer_once(b"HTTP/1.1 200 OK\r\ncontent-length: 2\r\n\r\n{}");
        probe(ok, "/healthz", Duration::from_secs(5)).unwrap();
        let bad = answer_once(b"HTTP/1.1 503 Service Unavailable\r\n\r\n");
        let e = probe(bad, "/healthz", Duration::from_secs(5)).unwrap_err();
        assert!(e.to_string().contains("503"), "{e}");
    }

    #[test]
    fn nothing_listening_is_a_connect_error() {
        let addr = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap();
        // the listener is dropped: the port is closed
        let e = probe(addr, "/healthz", Duration::from_secs(2)).unwrap_err();
        assert!(matches!(e, ProbeError::Connect { .. }), "{e}");
    }
}
