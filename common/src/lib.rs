//! What every LCX binary would otherwise write for itself (in the manner of
//! quickwit-common): nothing here knows about landmarks, worlds or policies.
//!
//! - [`logging`]: one `tracing` subscriber set-up, logs on stderr.
//! - [`shutdown`]: the future that resolves on Ctrl-C, SIGTERM or SIGHUP.
//! - [`address`]: the one stdout line a server prints with the address it
//!   bound, and how a parent finds it again.
//! - [`health`]: a blocking `GET /healthz` with `std` only (container health
//!   checks).
//! - [`child`]: start a binary (optionally pinned to CPUs), learn its address,
//!   stop it with SIGTERM then SIGKILL; CPU lists.
//! - [`tokens`]: the per-agent tokens file the server checks and the agents
//!   read their own token from.
//! - [`seal`]: the tag a robot puts on its observations under its token, so
//!   another robot can carry them to the server unaltered.

pub mod address;
pub mod child;
pub mod health;
pub mod logging;
pub mod seal;
pub mod shutdown;
pub mod tokens;
