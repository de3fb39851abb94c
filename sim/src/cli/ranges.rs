//! The valid range of every numeric flag of `lcx-sim`, checked where the
//! command line is parsed: a value outside it is refused with a message
//! naming the range, never turned into another world. The limits are the
//! library's where it has one ([`MAX_AGENTS`], [`MAX_OCCUPANCY`],
//! [`MIN_FOOTPRINT`], the radio's [`MAX_RANGE_M`] and
//! [`MAX_BYTES_PER_TICK`]).
//!
//! Each function is a clap `value_parser`; the ranges are repeated in the
//! flags' help (and checked against it by `sim/tests/flag_ranges.rs`).

use std::fmt::Display;
use std::str::FromStr;

use lcx_proto::radio::{MAX_BYTES_PER_TICK, MAX_RANGE_M};

use crate::scenario::{MAX_AGENTS, MAX_OCCUPANCY, MIN_FOOTPRINT};

/// Most obstacles `--obstacles` may ask for (the launcher's limit too). A
/// world places as many as fit without overlap (about 30 in the default
/// arena) and warns when it places fewer.
pub const MAX_OBSTACLES: usize = 200;
/// The longest duration a flag takes, seconds (a day).
pub const MAX_SECONDS: f64 = 86_400.0;
/// Most connections a listener may serve at once: Linux's default
/// `fs.nr_open`, the most file descriptors a process can have.
pub const MAX_CONNECTIONS: usize = 1 << 20;
/// Most rapier solver iterations (each costs time, none is needed past a
/// few for disks against boxes).
pub const MAX_SOLVER_ITERATIONS: usize = 100;
/// Largest `--scale` of a map's PNG, pixels per metre (about 10,000 pixels
/// across the default arena).
pub const MAX_SCALE: f32 = 20.0;
/// Largest `--cell-px` of a sensor grid's PNG (30 cells of 64 pixels).
pub const MAX_CELL_PX: u32 = 64;

/// `--seed`: any 64-bit seed.
pub fn seed(text: &str) -> Result<u64, String> {
    integer(text, 0, u64::MAX)
}

/// `--obstacles`: 0 to [`MAX_OBSTACLES`].
pub fn obstacles(text: &str) -> Result<usize, String> {
    integer(text, 0, MAX_OBSTACLES)
}

/// `--agents` and `--starts`: 1 to [`MAX_AGENTS`].
pub fn agents(text: &str) -> Result<usize, String> {
    integer(text, 1, MAX_AGENTS)
}

/// `--wait-for`: 0 to [`MAX_AGENTS`] (and at most `--agents`, checked with
/// the other flags).
pub fn wait_for(text: &str) -> Result<usize, String> {
    integer(text, 0, MAX_AGENTS)
}

/// `--max-ticks`: 1 or more.
pub fn ticks(text: &str) -> Result<u64, String> {
    at_least_one(text)
}

/// `--solver-iterations`: 1 to [`MAX_SOLVER_ITERATIONS`].
pub fn solver_iterations(text: &str) -> Result<usize, String> {
    integer(text, 1, MAX_SOLVER_ITERATIONS)
}

/// `--max-connections`: 1 to [`MAX_CONNECTIONS`].
pub fn connections(text: &str) -> Result<usize, String> {
    integer(text, 1, MAX_CONNECTIONS)
}

/// `--cell-px`: 1 to [`MAX_CELL_PX`].
pub fn cell_px(text: &str) -> Result<u32, String> {
    integer(text, 1, MAX_CELL_PX)
}

/// `--occupancy`: a fraction of the arena in [0, [`MAX_OCCUPANCY`]). A
/// percentage is refused with the fraction to write.
pub fn occupancy(text: &str) -> Result<f32, String> {
    match number::<f32>(text) {
        Some(value) if (0.0..MAX_OCCUPANCY).contains(&value) => Ok(value),
        Some(value) if (1.0..100.0 * MAX_OCCUPANCY).contains(&value) => Err(format!(
            "{value} is not a fraction of the arena in [0, {MAX_OCCUPANCY}): \
             write {} for {value}%",
            short(f64::from(value) / 100.0)
        )),
        _ => Err(format!(
            "an occupancy is a fraction of the arena in [0, {MAX_OCCUPANCY}), got `{text}`"
        )),
    }
}

/// `--destroy`: a probability in [0, 1].
pub fn probability(text: &str) -> Result<f32, String> {
    match number::<f32>(text) {
        Some(value) if (0.0..=1.0).contains(&value) => Ok(value),
        _ => Err(format!("a probability is in [0, 1], got `{text}`")),
    }
}

/// One radius of `--footprints`: at least [`MIN_FOOTPRINT`] metres.
pub fn footprint(text: &str) -> Result<f32, String> {
    match number::<f32>(text) {
        Some(value) if value >= MIN_FOOTPRINT => Ok(value),
        _ => Err(format!(
            "a footprint radius is {MIN_FOOTPRINT} m or more, got `{text}`"
        )),
    }
}

/// `--scale`: pixels per metre in (0, [`MAX_SCALE`]].
pub fn scale(text: &str) -> Result<f32, String> {
    match number::<f32>(text) {
        Some(value) if value > 0.0 && value <= MAX_SCALE => Ok(value),
        _ => Err(format!(
            "a scale is in (0, {MAX_SCALE}] pixels per metre, got `{text}`"
        )),
    }
}

/// `--x`, `--y` and `--heading`: any finite number.
pub fn finite(text: &str) -> Result<f32, String> {
    number(text).ok_or_else(|| format!("a finite number, got `{text}`"))
}

/// The timeouts: seconds in (0, [`MAX_SECONDS`]].
pub fn seconds(text: &str) -> Result<f64, String> {
    match number::<f64>(text) {
        Some(value) if value > 0.0 && value <= MAX_SECONDS => Ok(value),
        _ => Err(format!(
            "a duration is in (0, {MAX_SECONDS}] seconds (a day), got `{text}`"
        )),
    }
}

/// `--radio-range`: metres in (0, [`MAX_RANGE_M`]], or `inf` (unlimited,
/// as `f32::INFINITY`).
pub fn radio_range(text: &str) -> Result<f32, String> {
    if matches!(
        text.trim().to_ascii_lowercase().as_str(),
        "inf" | "infinity"
    ) {
        return Ok(f32::INFINITY);
    }
    match number::<f32>(text) {
        Some(value) if value > 0.0 && value <= MAX_RANGE_M => Ok(value),
        _ => Err(format!(
            "a radio range is in (0, {MAX_RANGE_M}] metres, or inf, got `{text}`"
        )),
    }
}

/// `--radio-obstacle-factor`: a fraction in [0, 1].
pub fn factor(text: &str) -> Result<f32, String> {
    match number::<f32>(text) {
        Some(value) if (0.0..=1.0).contains(&value) => Ok(value),
        _ => Err(format!("a range factor is in [0, 1], got `{text}`")),
    }
}

/// `--radio-loss`: a probability in [0, 1) (a radio that loses every frame
/// is no radio).
pub fn loss(text: &str) -> Result<f32, String> {
    match number::<f32>(text) {
        Some(value) if (0.0..1.0).contains(&value) => Ok(value),
        _ => Err(format!("a loss probability is in [0, 1), got `{text}`")),
    }
}

/// `--radio-bytes-per-tick`: 1 to [`MAX_BYTES_PER_TICK`].
pub fn bytes_per_tick(text: &str) -> Result<u32, String> {
    integer(text, 1, MAX_BYTES_PER_TICK)
}

/// `--base`: a point `X,Y`, two finite numbers of metres.
pub fn point(text: &str) -> Result<[f32; 2], String> {
    let refuse = || format!("a point is X,Y, two finite numbers of metres, got `{text}`");
    let (x, y) = text.split_once(',').ok_or_else(refuse)?;
    match (number::<f32>(x), number::<f32>(y)) {
        (Some(x), Some(y)) => Ok([x, y]),
        _ => Err(refuse()),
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

/// An integer of 1 or more.
fn at_least_one(text: &str) -> Result<u64, String> {
    match text.trim().parse::<u64>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(format!("an integer of 1 or more, got `{text}`")),
    }
}

/// `text` as a finite number, if it is one.
fn number<T: FromStr + Into<f64> + Copy>(text: &str) -> Option<T> {
    let value: T = text.trim().parse().ok()?;
    value.into().is_finite().then_some(value)
}

/// `x` with at most six decimals and no trailing zeros.
fn short(x: f64) -> String {
    let text = format!("{x:.6}");
    text.trim_end_matches('0').trim_end_matches('.').to_owned()
}
