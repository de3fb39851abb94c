//! The valid range of every numeric setting of `lcx`, checked where the
//! command line is parsed: a value outside it is refused with a message
//! naming the range, never turned into a different experiment.

/// Most agents one world takes (the sim's limit).
pub const MAX_AGENTS: u32 = 64;
/// Most obstacles `--obstacles` may ask for. A world places as many as fit
/// without overlap (about 30 in the default arena); the report says how
/// many it placed.
pub const MAX_OBSTACLES: u32 = 200;
/// The largest occupancy target (the sim's limit, a fraction of the arena).
pub const MAX_OCCUPANCY: f64 = 0.9;
/// The largest seed: each agent's seed is the run's times 1000 plus its id.
pub const MAX_SEED: u64 = u64::MAX / 1000 - 1;

/// `--occupancy`: a fraction of the arena in (0, [`MAX_OCCUPANCY`]).
pub fn occupancy(text: &str) -> Result<f64, String> {
    let value = number(text)?;
    if value > 0.0 && value < MAX_OCCUPANCY {
        Ok(value)
    } else if (1.0..100.0 * MAX_OCCUPANCY).contains(&value) {
        Err(format!(
            "{value} is not a fraction of the arena: write {} for {value}%",
            short(value / 100.0)
        ))
    } else {
        Err(format!(
            "an occupancy is a fraction of the arena in (0, {MAX_OCCUPANCY}), got {value}; \
             for no obstacles use --obstacles 0"
        ))
    }
}

/// `--destroy`: a probability in [0, 1].
pub fn probability(text: &str) -> Result<f64, String> {
    let value = number(text)?;
    if (0.0..=1.0).contains(&value) {
        Ok(value)
    } else {
        Err(format!("a probability is in [0, 1], got {value}"))
    }
}

/// `--jobs`: a count of 1 or more.
pub fn positive_count(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(format!("a count of 1 or more, got `{text}`")),
    }
}

/// `--radio-range`: metres in (0, [`MAX_RANGE_M`]], or `inf` (unlimited).
///
/// [`MAX_RANGE_M`]: lcx_proto::radio::MAX_RANGE_M
pub fn radio_range(text: &str) -> Result<f32, String> {
    let max = lcx_proto::radio::MAX_RANGE_M;
    if matches!(
        text.trim().to_ascii_lowercase().as_str(),
        "inf" | "infinity"
    ) {
        return Ok(f32::INFINITY);
    }
    let value = number(text)?;
    if value > 0.0 && value <= f64::from(max) {
        Ok(value as f32)
    } else {
        Err(format!(
            "a radio range is in (0, {max}] metres, or inf, got {value}"
        ))
    }
}

/// `--radio-obstacle-factor`: a fraction in [0, 1].
pub fn fraction(text: &str) -> Result<f32, String> {
    let value = number(text)?;
    if (0.0..=1.0).contains(&value) {
        Ok(value as f32)
    } else {
        Err(format!("a factor in [0, 1], got {value}"))
    }
}

/// `--radio-loss`: a probability in [0, 1) (a radio that loses every
/// frame is no radio).
pub fn loss(text: &str) -> Result<f32, String> {
    let value = number(text)?;
    if (0.0..1.0).contains(&value) {
        Ok(value as f32)
    } else {
        Err(format!("a loss probability is in [0, 1), got {value}"))
    }
}

/// `--base`: a point `X,Y` in metres.
pub fn point(text: &str) -> Result<[f32; 2], String> {
    let parts: Vec<&str> = text.split(',').collect();
    let [x, y] = parts.as_slice() else {
        return Err(format!("a point is X,Y in metres, got `{text}`"));
    };
    Ok([number(x)? as f32, number(y)? as f32])
}

fn number(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    if value.is_finite() {
        Ok(value)
    } else {
        Err(format!("`{text}` is not a finite number"))
    }
}

/// `x` with at most six decimals and no trailing zeros.
fn short(x: f64) -> String {
    let text = format!("{x:.6}");
    text.trim_end_matches('0').trim_end_matches('.').to_owned()
}
