//! The shutdown request every long-running binary waits for.

use std::fmt;

/// What asked the process to stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Signal {
    /// Ctrl-C in a terminal (SIGINT).
    Interrupt,
    /// SIGTERM: `kill`, a launcher stopping its children, `docker stop`.
    Terminate,
    /// SIGHUP: the terminal or the parent session went away.
    Hangup,
}

impl fmt::Display for Signal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Signal::Interrupt => "SIGINT",
            Signal::Terminate => "SIGTERM",
            Signal::Hangup => "SIGHUP",
        })
    }
}

/// Resolves on the first of SIGINT, SIGTERM or SIGHUP and says which.
///
/// The handlers are installed when this is first polled; a signal whose
/// handler cannot be installed (never the case on Linux) is simply not
/// waited for. Needs a tokio runtime with signal support (`full`).
pub async fn signal() -> Signal {
    use tokio::signal::unix::{SignalKind, signal};
    async fn one(kind: SignalKind) {
        match signal(kind) {
            Ok(mut stream) => {
                stream.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    }
    let which = tokio::select! {
        _ = one(SignalKind::interrupt()) => Signal::Interrupt,
        _ = one(SignalKind::terminate()) => Signal::Terminate,
        _ = one(SignalKind::hangup()) => Signal::Hangup,
    };
    tracing::info!(signal = %which, "shutdown requested");
    which
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_sigterm_to_this_process_resolves_the_future() {
        let waiting = tokio::spawn(signal());
        // let the handlers install before the signal is sent
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        nix::sys::signal::kill(nix::unistd::Pid::this(), nix::sys::signal::Signal::SIGTERM)
            .unwrap();
        let got = tokio::time::timeout(std::time::Duration::from_secs(5), waiting)
            .await
            .expect("the signal future resolved")
            .unwrap();
        assert_eq!(got, Signal::Terminate);
    }
}
