//! The valid range of every numeric flag of `lcx-server`, checked where the
//! command line (or the environment variable standing in for a flag) is
//! parsed: a value outside it is refused with a message naming the range.
//!
//! Each function is a clap `value_parser`; the ranges are repeated in the
//! flags' help (and checked against it by `server/tests/flag_ranges.rs`).

use std::fmt::Display;
use std::str::FromStr;

/// The longest timeout a flag takes, seconds (a day).
pub const MAX_SECONDS: f64 = 86_400.0;
/// Most connections served at once: Linux's default `fs.nr_open`, the most
/// file descriptors a process can have.
pub const MAX_CONNECTIONS: usize = 1 << 20;
/// Most agents `--create-tokens` makes tokens for (every write's token is
/// compared with each stored one).
pub const MAX_CREATED_TOKENS: u64 = 4096;

/// `--max-connections`: 1 to [`MAX_CONNECTIONS`].
pub fn connections(text: &str) -> Result<usize, String> {
    integer(text, 1, MAX_CONNECTIONS)
}

/// `--reserved-connections`: 0 to [`MAX_CONNECTIONS`] - 1 (and less than
/// `--max-connections`, checked with the other flags).
pub fn reserved_connections(text: &str) -> Result<usize, String> {
    integer(text, 0, MAX_CONNECTIONS - 1)
}

/// `--create-tokens`: 1 to [`MAX_CREATED_TOKENS`] agents.
pub fn created_tokens(text: &str) -> Result<u64, String> {
    integer(text, 1, MAX_CREATED_TOKENS)
}

/// The timeouts: seconds in (0, [`MAX_SECONDS`]].
pub fn seconds(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(value) if value > 0.0 && value <= MAX_SECONDS => Ok(value),
        _ => Err(format!(
            "a duration is in (0, {MAX_SECONDS}] seconds (a day), got `{text}`"
        )),
    }
}

/// An integer in `lo..=hi`, or a message naming the range.
fn integer<T>(text: &str, lo: T, hi: T) -> Result<T, String>
where
    T: FromStr + PartialOrd + Display + Copy,
{
    match text.trim().parse::<T>() {
        Ok(n) if lo <= n && n <= hi => Ok(n),
        _ => Err(format!("an integer from {lo} to {hi}, got `{text}`")),
    }
}
