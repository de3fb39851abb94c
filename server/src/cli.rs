//! The `lcx-server` command line: clap's [`Args`], every numeric flag (and
//! the environment variable standing in for it) checked where it is parsed
//! ([`ranges`]), with its range in `--help`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use crate::serve::Limits;

pub mod ranges;

/// The LCX server: the global landmark complex, durable on SQLite.
#[derive(Debug, clap::Parser)]
#[command(name = "lcx-server", version, about)]
pub struct Args {
    /// SQLite database file (created with its folder if missing).
    #[arg(long, default_value = "data/lcx-server.db", env = "LCX_DB")]
    pub db: PathBuf,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:7700", env = "LCX_LISTEN")]
    pub listen: SocketAddr,
    /// Do not keep the complex's Betti numbers (`/complex/homology` answers
    /// 404, the curve has no b0/b1 values); only to measure their cost.
    #[arg(long, env = "LCX_NO_HOMOLOGY")]
    pub no_homology: bool,
    /// Connections served at once, 1 to 1048576; more are answered 503 and
    /// closed at once. Keep it below `ulimit -n`.
    #[arg(long, default_value_t = 512, env = "LCX_MAX_CONNECTIONS",
          allow_negative_numbers = true, value_parser = ranges::connections)]
    pub max_connections: usize,
    /// Of --max-connections, the places kept for the agents (writes and
    /// pages of the log with a token) and /healthz: taken only when all
    /// others are, and then serving nothing else, so readers cannot lock the
    /// agents out. 0 to 1048575 and less than --max-connections; an eighth
    /// of it by default (64 of 512).
    #[arg(long, env = "LCX_RESERVED_CONNECTIONS",
          allow_negative_numbers = true, value_parser = ranges::reserved_connections)]
    pub reserved_connections: Option<usize>,
    /// Seconds a request head may take to arrive; also how long a
    /// kept-alive connection may stay idle. In (0, 86400].
    #[arg(long, default_value_t = 10.0, env = "LCX_HEAD_TIMEOUT_S",
          allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub head_timeout_s: f64,
    /// Seconds a request body may take to arrive (then 408), in (0, 86400].
    #[arg(long, default_value_t = 10.0, env = "LCX_BODY_TIMEOUT_S",
          allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub body_timeout_s: f64,
    /// Seconds a client may take nothing of what it is sent (an answer, a
    /// live stream) before its connection is closed, in (0, 86400].
    #[arg(long, default_value_t = 10.0, env = "LCX_WRITE_TIMEOUT_S",
          allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub write_timeout_s: f64,
    /// Per-agent tokens, one `<agent id> <token>` line each: writes then
    /// need `Authorization: Bearer <token>` with the token of the agent they
    /// name. Without it any client can post as any agent (a warning says so).
    #[arg(long, env = "LCX_TOKENS")]
    pub tokens: Option<PathBuf>,
    /// With --tokens: when the file does not exist, create it with random
    /// tokens for agents 0..N (owner-only permissions) and use it; N is 1
    /// to 4096.
    #[arg(long, requires = "tokens", env = "LCX_CREATE_TOKENS",
          allow_negative_numbers = true, value_parser = ranges::created_tokens)]
    pub create_tokens: Option<u64>,
    /// Only probe `GET /healthz` of a server listening on `--listen` and exit
    /// 0 when it answers 200, 1 otherwise (a container's health check; the
    /// image has no curl).
    #[arg(long)]
    pub health_check: bool,
}

impl Args {
    /// The accept loop's limits: the flags checked together
    /// (`--reserved-connections` below `--max-connections`), each value
    /// already checked when it was parsed.
    pub fn limits(&self) -> anyhow::Result<Limits> {
        let reserved_connections = self
            .reserved_connections
            .unwrap_or(self.max_connections / 8);
        anyhow::ensure!(
            reserved_connections < self.max_connections,
            "--reserved-connections ({reserved_connections}) must be less than --max-connections ({})",
            self.max_connections
        );
        Ok(Limits {
            max_connections: self.max_connections,
            reserved_connections,
            head_timeout: Duration::from_secs_f64(self.head_timeout_s),
            body_timeout: Duration::from_secs_f64(self.body_timeout_s),
            write_timeout: Duration::from_secs_f64(self.write_timeout_s),
        })
    }
}
