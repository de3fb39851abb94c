//! The radio model (docs/design.md#15-radio): how the robots and the base
//! station reach each other when `--comms radio`, and the settings that
//! describe it. The sim owns the radio: it knows the positions, applies this
//! model at every tick and tells each robot only what a real radio would
//! (which peers it hears, whether the base is in reach, the frames that
//! arrived).
//!
//! - Range: two radios at distance `d` hear each other when
//!   `d <= range * obstacle_factor^k`, `k` the number of obstacles the
//!   straight line between them crosses (the arena's outer walls are never
//!   between two robots). The factor models a wall's attenuation as a cut
//!   of the range; `0` makes obstacles opaque.
//! - Loss: each frame to each receiver is lost with probability `loss`, by
//!   a hash of `(seed, tick, sender, receiver, frame)`, so a lockstep run is
//!   a function of its seed whatever order the sim handles agents in.
//! - Bandwidth: a robot sends at most `bytes_per_tick` per tick, saved up
//!   over the ticks of a hold to at most [`BURST_TICKS`] ticks' worth.

use serde::{Deserialize, Serialize};

/// How the team's knowledge travels (`--comms`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Comms {
    /// Every robot reaches the server from anywhere, at every tick.
    #[default]
    Global,
    /// Robots reach each other and the base station only within radio range.
    Radio,
}

impl Comms {
    pub fn as_str(&self) -> &'static str {
        match self {
            Comms::Global => "global",
            Comms::Radio => "radio",
        }
    }
}

impl std::fmt::Display for Comms {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Comms {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "global" => Ok(Comms::Global),
            "radio" => Ok(Comms::Radio),
            _ => Err(format!("unknown comms `{s}` (expected global or radio)")),
        }
    }
}

/// Default line-of-sight range, metres: a low-power 2.4 GHz link in a
/// cluttered site, 2.7 sensor ranges, a twelfth of the arena's length, so
/// that a team spread over the arena is partitioned most of the time.
pub const DEFAULT_RANGE_M: f32 = 40.0;
/// Default range factor per obstacle crossed: a wall of about 9 dB under a
/// path-loss exponent of 3 halves the range.
pub const DEFAULT_OBSTACLE_FACTOR: f32 = 0.5;
/// Default loss probability of one frame at one receiver.
pub const DEFAULT_LOSS: f32 = 0.1;
/// Default budget, bytes per tick per robot: 10 kB/s at 10 decisions a
/// second, a low-rate mesh radio's useful throughput.
pub const DEFAULT_BYTES_PER_TICK: u32 = 1024;
/// Default base station: the arena's centre, as far from every start
/// corner as from any other, so no robot starts favoured.
pub const DEFAULT_BASE: [f32; 2] = [0.0, 0.0];
/// Ticks of budget a robot may save up (over a hold) and spend at once.
pub const BURST_TICKS: u32 = 10;
/// Largest range a setting may name, metres (`None` is unlimited).
pub const MAX_RANGE_M: f32 = 100_000.0;
/// Largest per-tick budget a setting may name, bytes.
pub const MAX_BYTES_PER_TICK: u32 = 1 << 20;

/// The radio's settings, the same for every robot and the base.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioSettings {
    /// Line-of-sight range, metres; `None`: unlimited (every robot hears
    /// every other and the base, still with loss and the budget).
    pub range_m: Option<f32>,
    /// Range factor per obstacle crossed, in `[0, 1]`.
    pub obstacle_factor: f32,
    /// Loss probability of one frame at one receiver, in `[0, 1)`.
    pub loss: f32,
    /// Bytes a robot may send per tick.
    pub bytes_per_tick: u32,
    /// Where the base station (the server's radio) stands, metres.
    pub base: [f32; 2],
}

impl Default for RadioSettings {
    fn default() -> Self {
        Self {
            range_m: Some(DEFAULT_RANGE_M),
            obstacle_factor: DEFAULT_OBSTACLE_FACTOR,
            loss: DEFAULT_LOSS,
            bytes_per_tick: DEFAULT_BYTES_PER_TICK,
            base: DEFAULT_BASE,
        }
    }
}

/// A radio setting out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct BadRadioSetting(pub String);

impl RadioSettings {
    /// Checks every field against its range.
    pub fn validate(&self) -> Result<(), BadRadioSetting> {
        let bad = |s: String| Err(BadRadioSetting(s));
        if let Some(r) = self.range_m
            && !(r > 0.0 && r <= MAX_RANGE_M)
        {
            return bad(format!(
                "radio range is in (0, {MAX_RANGE_M}] m or inf, got {r}"
            ));
        }
        if !(0.0..=1.0).contains(&self.obstacle_factor) {
            return bad(format!(
                "the range factor per obstacle is in [0, 1], got {}",
                self.obstacle_factor
            ));
        }
        if !(0.0..1.0).contains(&self.loss) {
            return bad(format!(
                "radio loss is a probability in [0, 1), got {}",
                self.loss
            ));
        }
        if self.bytes_per_tick == 0 || self.bytes_per_tick > MAX_BYTES_PER_TICK {
            return bad(format!(
                "the radio budget is 1..={MAX_BYTES_PER_TICK} bytes per tick, got {}",
                self.bytes_per_tick
            ));
        }
        if !self.base.iter().all(|v| v.is_finite()) {
            return bad(format!(
                "the base position must be finite, got {:?}",
                self.base
            ));
        }
        Ok(())
    }

    /// Whether two radios `distance` metres apart, with `crossings`
    /// obstacles on the line between them, hear each other.
    pub fn in_reach(&self, distance: f32, crossings: u32) -> bool {
        match self.range_m {
            None => true,
            Some(range) => {
                let reach = range * self.obstacle_factor.powi(crossings.min(64) as i32);
                distance <= reach
            }
        }
    }

    /// Whether frame `frame` of `sender` at `tick` is lost at `receiver`.
    pub fn lost(&self, seed: u64, tick: u64, sender: u32, receiver: u32, frame: u32) -> bool {
        if self.loss <= 0.0 {
            return false;
        }
        let mut h = splitmix(seed ^ 0x7261_6469_6f00_0000);
        h = splitmix(h ^ tick);
        h = splitmix(h ^ (u64::from(sender) << 32 | u64::from(receiver)));
        h = splitmix(h ^ u64::from(frame));
        // the top 24 bits as a uniform draw in [0, 1)
        ((h >> 40) as f32 / (1u64 << 24) as f32) < self.loss
    }
}

/// The radio as a command line names it: the mode and each setting given,
/// `None` for one left at its default. `lcx up`, `lcx bench` and
/// `lcx-sim serve` turn their flags into the settings through it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RadioFlags {
    pub comms: Comms,
    /// Metres; infinite: unlimited.
    pub range_m: Option<f32>,
    pub obstacle_factor: Option<f32>,
    pub loss: Option<f32>,
    pub bytes_per_tick: Option<u32>,
    pub base: Option<[f32; 2]>,
}

impl RadioFlags {
    /// The settings in radio mode, `None` with global comms. A radio flag
    /// without radio comms is refused, naming the flag: it would change
    /// nothing.
    pub fn settings(&self) -> Result<Option<RadioSettings>, BadRadioSetting> {
        if self.comms == Comms::Global {
            let given = [
                ("--radio-range", self.range_m.is_some()),
                ("--radio-obstacle-factor", self.obstacle_factor.is_some()),
                ("--radio-loss", self.loss.is_some()),
                ("--radio-bytes-per-tick", self.bytes_per_tick.is_some()),
                ("--base", self.base.is_some()),
            ];
            return match given.iter().find(|(_, set)| *set) {
                Some((flag, _)) => Err(BadRadioSetting(format!("{flag} needs --comms radio"))),
                None => Ok(None),
            };
        }
        let settings = RadioSettings {
            range_m: match self.range_m {
                Some(r) if r.is_infinite() => None,
                Some(r) => Some(r),
                None => Some(DEFAULT_RANGE_M),
            },
            obstacle_factor: self.obstacle_factor.unwrap_or(DEFAULT_OBSTACLE_FACTOR),
            loss: self.loss.unwrap_or(DEFAULT_LOSS),
            bytes_per_tick: self.bytes_per_tick.unwrap_or(DEFAULT_BYTES_PER_TICK),
            base: self.base.unwrap_or(DEFAULT_BASE),
        };
        settings.validate()?;
        Ok(Some(settings))
    }
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reach_shrinks_by_the_factor_per_obstacle() {
        let s = RadioSettings::default();
        assert!(s.in_reach(40.0, 0));
        assert!(!s.in_reach(40.1, 0));
        assert!(s.in_reach(20.0, 1) && !s.in_reach(20.1, 1));
        assert!(s.in_reach(10.0, 2) && !s.in_reach(10.1, 2));
        let opaque = RadioSettings {
            obstacle_factor: 0.0,
            ..s
        };
        assert!(!opaque.in_reach(0.5, 1) && opaque.in_reach(39.0, 0));
        let unlimited = RadioSettings { range_m: None, ..s };
        assert!(unlimited.in_reach(1e9, 99));
    }

    #[test]
    fn loss_is_a_seeded_draw_at_the_set_rate() {
        let s = RadioSettings {
            loss: 0.25,
            ..RadioSettings::default()
        };
        let n = 40_000;
        let lost = (0..n)
            .filter(|&i| s.lost(7, i / 4, 1, 2, (i % 4) as u32))
            .count();
        let rate = lost as f64 / n as f64;
        assert!((rate - 0.25).abs() < 0.01, "rate {rate}");
        assert_eq!(s.lost(7, 3, 1, 2, 0), s.lost(7, 3, 1, 2, 0));
        let differs = (0..64).any(|t| s.lost(7, t, 1, 2, 0) != s.lost(8, t, 1, 2, 0));
        assert!(differs, "the seed changes the draws");
        let none = RadioSettings { loss: 0.0, ..s };
        assert!((0..1000).all(|t| !none.lost(1, t, 0, 1, 0)));
    }

    #[test]
    fn flags_take_their_defaults_and_need_radio_comms() {
        let radio = RadioFlags {
            comms: Comms::Radio,
            ..Default::default()
        };
        assert_eq!(radio.settings(), Ok(Some(RadioSettings::default())));
        let inf = RadioFlags {
            range_m: Some(f32::INFINITY),
            ..radio
        };
        assert_eq!(inf.settings().unwrap().unwrap().range_m, None);
        assert_eq!(RadioFlags::default().settings(), Ok(None));
        let stray = RadioFlags {
            loss: Some(0.2),
            ..Default::default()
        };
        assert_eq!(
            stray.settings().unwrap_err().0,
            "--radio-loss needs --comms radio"
        );
        let bad = RadioFlags {
            loss: Some(1.0),
            ..radio
        };
        assert!(bad.settings().is_err());
    }

    #[test]
    fn settings_are_checked_and_have_a_json_shape() {
        assert!(RadioSettings::default().validate().is_ok());
        for bad in [
            RadioSettings {
                range_m: Some(0.0),
                ..Default::default()
            },
            RadioSettings {
                range_m: Some(f32::NAN),
                ..Default::default()
            },
            RadioSettings {
                obstacle_factor: 1.5,
                ..Default::default()
            },
            RadioSettings {
                loss: 1.0,
                ..Default::default()
            },
            RadioSettings {
                bytes_per_tick: 0,
                ..Default::default()
            },
            RadioSettings {
                base: [f32::INFINITY, 0.0],
                ..Default::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        let json = serde_json::to_string(&RadioSettings::default()).unwrap();
        assert_eq!(
            json,
            r#"{"range_m":40.0,"obstacle_factor":0.5,"loss":0.1,"bytes_per_tick":1024,"base":[0.0,0.0]}"#
        );
        assert_eq!("Radio".parse::<Comms>(), Ok(Comms::Radio));
        assert!("mesh".parse::<Comms>().is_err());
    }
}
