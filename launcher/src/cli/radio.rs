//! `--comms` and the radio's flags, shared by `lcx up` and `lcx bench`.

use lcx_proto::radio::{Comms, RadioFlags, RadioSettings};

use crate::ranges;

/// How the team's knowledge travels, and the radio's model when it is by radio.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct RadioArgs {
    /// `global`: every robot reaches the server from anywhere, at every
    /// tick. `radio`: robots reach each other and the base station (the
    /// server) only within radio range, and share observations when they
    /// meet.
    #[arg(long, default_value_t = Comms::Global)]
    pub comms: Comms,
    /// Radio range on a clear line, metres, in (0, 100000], or `inf`
    /// (default 40).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::radio_range)]
    pub radio_range: Option<f32>,
    /// Range factor per obstacle the line between two radios crosses, in
    /// [0, 1]; 0 makes obstacles opaque (default 0.5).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::fraction)]
    pub radio_obstacle_factor: Option<f32>,
    /// Probability that one frame is lost at one receiver, in [0, 1)
    /// (default 0.1).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::loss)]
    pub radio_loss: Option<f32>,
    /// Bytes a robot may send per tick, 1 to 1048576 (default 1024).
    #[arg(long, allow_negative_numbers = true,
          value_parser = clap::value_parser!(u32).range(1..=i64::from(lcx_proto::radio::MAX_BYTES_PER_TICK)))]
    pub radio_bytes_per_tick: Option<u32>,
    /// Where the base station stands, `X,Y` in metres (default `0,0`, the
    /// arena's centre).
    #[arg(long, allow_hyphen_values = true, value_parser = ranges::point)]
    pub base: Option<[f32; 2]>,
}

impl RadioArgs {
    /// The comms mode and, in radio mode, the radio's settings. A radio
    /// flag without `--comms radio` is refused: it would change nothing.
    pub fn settings(&self) -> Result<(Comms, Option<RadioSettings>), String> {
        let flags = RadioFlags {
            comms: self.comms,
            range_m: self.radio_range,
            obstacle_factor: self.radio_obstacle_factor,
            loss: self.radio_loss,
            bytes_per_tick: self.radio_bytes_per_tick,
            base: self.base,
        };
        let settings = flags.settings().map_err(|e| e.to_string())?;
        Ok((self.comms, settings))
    }
}
