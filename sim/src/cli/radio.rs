//! `lcx-sim serve`'s `--comms` and the radio's flags, and the
//! [`RadioSettings`] they make (docs/sim.md, "The radio").

use clap::Args;
use lcx_proto::radio::{Comms, RadioFlags, RadioSettings};

use super::ranges;

/// How the team's knowledge travels, and the radio the sim lends every
/// robot when it is by radio.
#[derive(Args, Clone, Copy, Debug)]
pub struct RadioArgs {
    /// `global` (no radio: every robot reaches the server from anywhere)
    /// or `radio` (the sim lends each robot a radio: acts carry messages,
    /// answers the frames heard, the peers in reach and the base's reach).
    #[arg(long, default_value_t = Comms::Global)]
    pub comms: Comms,
    /// Radio range on a clear line, metres, in (0, 100000], or `inf`
    /// (default 40).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::radio_range)]
    pub radio_range: Option<f32>,
    /// Range factor per obstacle the line between two radios crosses, in
    /// [0, 1]; 0 makes obstacles opaque (default 0.5).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::factor)]
    pub radio_obstacle_factor: Option<f32>,
    /// Probability that one frame is lost at one receiver, in [0, 1)
    /// (default 0.1).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::loss)]
    pub radio_loss: Option<f32>,
    /// Bytes a robot may send per tick, 1 to 1048576 (default 1024).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::bytes_per_tick)]
    pub radio_bytes_per_tick: Option<u32>,
    /// Where the base station (the server's radio) stands, X,Y in metres
    /// (default 0,0, the arena's centre).
    #[arg(long, allow_hyphen_values = true, value_parser = ranges::point)]
    pub base: Option<[f32; 2]>,
}

impl RadioArgs {
    /// The radio's settings with `--comms radio` (`None` in a global
    /// world). A radio flag without `--comms radio` is refused: it would
    /// change nothing.
    pub fn settings(&self) -> anyhow::Result<Option<RadioSettings>> {
        Ok(self.flags().settings()?)
    }

    fn flags(&self) -> RadioFlags {
        RadioFlags {
            comms: self.comms,
            range_m: self.radio_range,
            obstacle_factor: self.radio_obstacle_factor,
            loss: self.radio_loss,
            bytes_per_tick: self.radio_bytes_per_tick,
            base: self.base,
        }
    }
}
