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
    /// The launcher that started this process is gone (killed, even with
    /// SIGKILL): see [`PARENT_PID_ENV`].
    ParentGone,
}

/// Set by a launcher in its children's environment to its own pid: a child
/// whose parent is no longer that process (it died and the child was
/// re-parented) shuts down as if it had been sent SIGTERM. What
/// `PR_SET_PDEATHSIG` does, without `unsafe` in a pre-exec hook.
pub const PARENT_PID_ENV: &str = "LCX_EXIT_WITH_PARENT";

/// How often a child compares its parent's pid with [`PARENT_PID_ENV`].
const PARENT_POLL: std::time::Duration = std::time::Duration::from_millis(250);

impl fmt::Display for Signal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Signal::Interrupt => "SIGINT",
            Signal::Terminate => "SIGTERM",
            Signal::Hangup => "SIGHUP",
            Signal::ParentGone => "parent gone",
        })
    }
}

/// Resolves on the first of SIGINT, SIGTERM or SIGHUP, or when the parent
/// named by [`PARENT_PID_ENV`] is gone, and says which.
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
        _ = parent_gone() => Signal::ParentGone,
    };
    tracing::info!(signal = %which, "shutdown requested");
    which
}

/// Resolves once this process's parent is not the pid in [`PARENT_PID_ENV`];
/// never when the variable is unset or not a pid.
async fn parent_gone() {
    let Some(expected) = std::env::var(PARENT_PID_ENV)
        .ok()
        .and_then(|v| v.trim().parse::<u32>().ok())
    else {
        return std::future::pending().await;
    };
    loop {
        if std::os::unix::process::parent_id() != expected {
            return;
        }
        tokio::time::sleep(PARENT_POLL).await;
    }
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
