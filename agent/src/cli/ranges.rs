//! The valid range of every numeric flag of `lcx-agent`, checked where the
//! command line (or the environment variable standing in for a flag) is
//! parsed: a value outside it is refused with a message naming the range.
//!
//! Each function is a clap `value_parser`; the ranges are repeated in the
//! flags' help (and checked against it by `agent/tests/flag_ranges.rs`).

use std::fmt::Display;
use std::str::FromStr;

use lcx_proto::server_api::MAX_AGENT_ID;

/// The longest duration a flag takes, seconds (a day).
pub const MAX_SECONDS: f64 = 86_400.0;
/// Most registration attempts (with the 2 s backoff between them, hours of
/// trying).
pub const MAX_REGISTER_ATTEMPTS: u32 = 10_000;
/// Most ONNX Runtime intra-op threads.
pub const MAX_THREADS: usize = 256;

/// `--seed`: any 64-bit seed (each agent adds its id, wrapping).
pub fn seed(text: &str) -> Result<u64, String> {
    integer(text, 0, u64::MAX)
}

/// `--agent-id`: 0 to [`MAX_AGENT_ID`], the ids the server stores.
pub fn agent_id(text: &str) -> Result<u64, String> {
    integer(text, 0, MAX_AGENT_ID)
}

/// `--max-decisions` and `--until-observations`: 1 or more.
pub fn at_least_one(text: &str) -> Result<u64, String> {
    match text.trim().parse::<u64>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(format!("an integer of 1 or more, got `{text}`")),
    }
}

/// `--register-attempts`: 1 to [`MAX_REGISTER_ATTEMPTS`].
pub fn register_attempts(text: &str) -> Result<u32, String> {
    integer(text, 1, MAX_REGISTER_ATTEMPTS)
}

/// `--threads`: 1 to [`MAX_THREADS`].
pub fn threads(text: &str) -> Result<usize, String> {
    integer(text, 1, MAX_THREADS)
}

/// Timeouts and intervals: seconds in (0, [`MAX_SECONDS`]].
pub fn seconds(text: &str) -> Result<f64, String> {
    match number(text) {
        Some(value) if value > 0.0 && value <= MAX_SECONDS => Ok(value),
        _ => Err(format!(
            "a duration is in (0, {MAX_SECONDS}] seconds (a day), got `{text}`"
        )),
    }
}

/// Waits that may be none: seconds in [0, [`MAX_SECONDS`]].
pub fn seconds_or_none(text: &str) -> Result<f64, String> {
    match number(text) {
        Some(value) if (0.0..=MAX_SECONDS).contains(&value) => Ok(value),
        _ => Err(format!(
            "a duration is in [0, {MAX_SECONDS}] seconds (a day), got `{text}`"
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

/// `text` as a finite number, if it is one.
fn number(text: &str) -> Option<f64> {
    let value: f64 = text.trim().parse().ok()?;
    value.is_finite().then_some(value)
}
