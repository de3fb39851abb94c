//! The radio of a `--comms radio` world (docs/sim.md, "The radio"): the
//! sim owns it, since it knows where every robot is.
//!
//! - An act's messages leave at the act's tick `t`, each within the
//!   sender's budget (a token bucket of `bytes_per_tick` per tick, holding
//!   at most [`BURST_TICKS`] ticks' worth, full at registration); one that
//!   does not fit is refused and later smaller ones may still go.
//! - At the tick boundary `t -> t + 1`, with the positions after the step,
//!   each message reaches every other live agent in reach
//!   ([`RadioSettings::in_reach`]) unless the seeded loss model drops it
//!   there ([`RadioSettings::lost`]). Frames go in order of (tick, sender,
//!   place among the sender's messages of the tick), a function of the
//!   seed alone.
//! - An inbox keeps at most [`MAX_INBOX_FRAMES`] frames, dropping the
//!   oldest; each answer drains it, with the peers heard and the base's
//!   reach at the answer's tick.
//!
//! A message is held once ([`Arc`]) whatever the number of its receivers.

use std::collections::VecDeque;
use std::sync::Arc;

use lcx_proto::radio::{BURST_TICKS, RadioSettings};
use lcx_proto::sim_api::{
    MAX_INBOX_FRAMES, MAX_RADIO_MESSAGE_BYTES, MAX_RADIO_MESSAGES, RadioCounters, RadioFrame,
    RadioInbox, RadioLink, RadioState,
};
use lcx_proto::team::TeamMessage;

use super::ApiError;
use super::agents::AgentSlot;
use crate::world::World;

mod reach;
#[cfg(test)]
mod tests;

use reach::Reach;

/// A message an act put on the radio, until its tick ends.
struct Sent {
    tick: u64,
    from: u32,
    /// Its place among the sender's messages of the tick.
    index: u32,
    bytes: u32,
    message: Arc<TeamMessage>,
}

/// A frame waiting in an inbox.
struct Frame {
    from: u32,
    tick: u64,
    message: Arc<TeamMessage>,
}

/// One agent's radio.
#[derive(Default)]
struct Link {
    /// Budget left, bytes, as of tick `credit_at`.
    credit: u64,
    credit_at: u64,
    inbox: VecDeque<Frame>,
    /// Messages refused and frames dropped since the last answer.
    refused: u32,
    overflowed: u32,
    /// Frames that reached the inbox so far.
    arrived: u64,
    /// Messages sent at tick `sent_at` (the next one's place).
    sent_count: u32,
    sent_at: u64,
}

impl Link {
    /// Grows the budget by `per_tick` for each tick up to `tick`, to `cap`.
    fn refill(&mut self, tick: u64, per_tick: u64, cap: u64) {
        if tick > self.credit_at {
            let grown = (tick - self.credit_at).saturating_mul(per_tick);
            self.credit = self.credit.saturating_add(grown).min(cap);
            self.credit_at = tick;
        }
    }
}

/// What a hold with `wake.radio_change` compares each tick against.
pub(super) struct Mark {
    heard: Vec<u32>,
    base: bool,
    arrived: u64,
}

/// The radio of the world: every agent's link, the messages of the tick
/// and the reach table.
pub(super) struct Radio {
    settings: RadioSettings,
    /// The world's seed (the loss model's).
    seed: u64,
    links: Vec<Link>,
    outbox: Vec<Sent>,
    reach: Reach,
    counters: RadioCounters,
    /// Reused by each computation of the reach table.
    positions: Vec<[f32; 2]>,
    live: Vec<bool>,
}

/// An agent on the air: registered and live.
fn on_air(slot: &AgentSlot) -> bool {
    slot.claimed && slot.live
}

/// The JSON length of `message`, or `None` past [`MAX_RADIO_MESSAGE_BYTES`]
/// (counted without writing it anywhere, and stopped there).
fn json_len(message: &TeamMessage) -> Option<usize> {
    struct Count(usize);
    impl std::io::Write for Count {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0 += buf.len();
            if self.0 > MAX_RADIO_MESSAGE_BYTES {
                return Err(std::io::Error::other("over the limit"));
            }
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let mut count = Count(0);
    serde_json::to_writer(&mut count, message).ok()?;
    Some(count.0)
}

/// The checks of an act's radio messages that need no world; the JSON
/// length of each. `radio`: the world runs `--comms radio`.
pub(super) fn check_messages(messages: &[TeamMessage], radio: bool) -> Result<Vec<u32>, ApiError> {
    if messages.is_empty() {
        return Ok(Vec::new());
    }
    if !radio {
        return Err(ApiError::RadioOff);
    }
    if messages.len() > MAX_RADIO_MESSAGES {
        return Err(ApiError::TooManyRadioMessages(messages.len()));
    }
    messages
        .iter()
        .enumerate()
        .map(|(index, m)| {
            m.validate()
                .map_err(|source| ApiError::BadRadioMessage { index, source })?;
            json_len(m)
                .map(|n| n as u32)
                .ok_or(ApiError::RadioMessageTooLarge { index })
        })
        .collect()
}

impl Radio {
    pub(super) fn new(settings: RadioSettings, seed: u64) -> Self {
        Radio {
            settings,
            seed,
            links: Vec::new(),
            outbox: Vec::new(),
            reach: Reach::default(),
            counters: RadioCounters::default(),
            positions: Vec::new(),
            live: Vec::new(),
        }
    }

    /// What a registering robot's radio may send.
    pub(super) fn link(settings: &RadioSettings) -> RadioLink {
        RadioLink {
            bytes_per_tick: settings.bytes_per_tick,
            burst_ticks: BURST_TICKS,
        }
    }

    fn per_tick(&self) -> u64 {
        u64::from(self.settings.bytes_per_tick)
    }

    fn cap(&self) -> u64 {
        self.per_tick() * u64::from(BURST_TICKS)
    }

    /// Agent `idx` registered at `tick`: a full budget, an empty inbox.
    pub(super) fn claim(&mut self, idx: usize, tick: u64) {
        if self.links.len() <= idx {
            self.links.resize_with(idx + 1, Link::default);
        }
        self.links[idx] = Link {
            credit: self.cap(),
            credit_at: tick,
            ..Link::default()
        };
        self.reach.invalidate();
    }

    /// An agent came on or went off the air within the tick.
    pub(super) fn live_changed(&mut self) {
        self.reach.invalidate();
    }

    /// Puts agent `idx`'s messages of an act at `tick` on the air, in
    /// order, each that fits its budget (`sizes`: their JSON lengths).
    pub(super) fn send(
        &mut self,
        idx: usize,
        tick: u64,
        messages: Vec<TeamMessage>,
        sizes: &[u32],
    ) {
        let (per_tick, cap) = (self.per_tick(), self.cap());
        let link = &mut self.links[idx];
        link.refill(tick, per_tick, cap);
        if link.sent_at != tick {
            link.sent_at = tick;
            link.sent_count = 0;
        }
        for (message, &bytes) in messages.into_iter().zip(sizes) {
            let index = link.sent_count;
            link.sent_count += 1;
            if u64::from(bytes) > link.credit {
                link.refused += 1;
                self.counters.refused_messages += 1;
                continue;
            }
            link.credit -= u64::from(bytes);
            self.counters.sent_messages += 1;
            self.counters.sent_bytes += u64::from(bytes);
            self.outbox.push(Sent {
                tick,
                from: idx as u32,
                index,
                bytes,
                message: Arc::new(message),
            });
        }
    }

    /// The reach table of `tick`, computed if it is not the one held.
    fn ensure_reach(&mut self, world: &World, agents: &[AgentSlot], tick: u64) {
        if self.reach.holds(tick, agents.len()) {
            return;
        }
        self.positions.clear();
        self.positions.extend((0..agents.len()).map(|i| {
            let p = world.pose(i);
            [p.x, p.y]
        }));
        self.live.clear();
        self.live.extend(agents.iter().map(on_air));
        let obstacles = &world.map().obstacles;
        self.counters.contacts +=
            self.reach
                .compute(&self.settings, obstacles, tick, &self.positions, &self.live);
    }

    /// The tick boundary `tick - 1 -> tick`, positions after the step: the
    /// messages of the tick that ended reach the agents in reach.
    pub(super) fn deliver(&mut self, world: &World, agents: &[AgentSlot], tick: u64) {
        if self.outbox.is_empty() {
            return;
        }
        self.ensure_reach(world, agents, tick);
        let mut outbox = std::mem::take(&mut self.outbox);
        outbox.sort_unstable_by_key(|m| (m.tick, m.from, m.index));
        for sent in outbox.drain(..) {
            let from = sent.from as usize;
            for (to, slot) in agents.iter().enumerate() {
                if to == from || !self.reach.pair(from, to) || !on_air(slot) {
                    continue;
                }
                if self
                    .settings
                    .lost(self.seed, sent.tick, sent.from, to as u32, sent.index)
                {
                    self.counters.lost_frames += 1;
                    continue;
                }
                self.push_frame(to, &sent);
            }
        }
        self.outbox = outbox;
    }

    /// Puts a frame of `sent` in agent `to`'s inbox, dropping its oldest
    /// when the inbox is full.
    fn push_frame(&mut self, to: usize, sent: &Sent) {
        let link = &mut self.links[to];
        link.inbox.push_back(Frame {
            from: sent.from,
            tick: sent.tick,
            message: Arc::clone(&sent.message),
        });
        link.arrived += 1;
        self.counters.delivered_frames += 1;
        self.counters.delivered_bytes += u64::from(sent.bytes);
        while link.inbox.len() > MAX_INBOX_FRAMES {
            link.inbox.pop_front();
            link.overflowed += 1;
            self.counters.overflowed_frames += 1;
        }
    }

    /// The agents on the air that agent `idx` hears now, in order.
    fn heard<'a>(&'a self, agents: &'a [AgentSlot], idx: usize) -> impl Iterator<Item = u32> + 'a {
        (0..agents.len())
            .filter(move |&j| j != idx && self.reach.pair(idx, j) && on_air(&agents[j]))
            .map(|j| j as u32)
    }

    /// Agent `idx`'s answer at `tick`: its inbox (drained), the peers it
    /// hears, the base's reach, its budget.
    pub(super) fn inbox(
        &mut self,
        world: &World,
        agents: &[AgentSlot],
        idx: usize,
        tick: u64,
    ) -> RadioInbox {
        self.ensure_reach(world, agents, tick);
        let heard = self.heard(agents, idx).collect();
        let base = self.reach.base(idx);
        let (per_tick, cap) = (self.per_tick(), self.cap());
        let link = &mut self.links[idx];
        link.refill(tick, per_tick, cap);
        RadioInbox {
            heard,
            base,
            frames: link
                .inbox
                .drain(..)
                .map(|f| RadioFrame {
                    from: f.from,
                    tick: f.tick,
                    message: Arc::unwrap_or_clone(f.message),
                })
                .collect(),
            budget: u32::try_from(link.credit).unwrap_or(u32::MAX),
            refused: std::mem::take(&mut link.refused),
            overflowed: std::mem::take(&mut link.overflowed),
        }
    }

    /// What a hold of agent `idx` beginning at `tick` with
    /// `wake.radio_change` watches.
    pub(super) fn mark(
        &mut self,
        world: &World,
        agents: &[AgentSlot],
        idx: usize,
        tick: u64,
    ) -> Mark {
        self.ensure_reach(world, agents, tick);
        Mark {
            heard: self.heard(agents, idx).collect(),
            base: self.reach.base(idx),
            arrived: self.links[idx].arrived,
        }
    }

    /// Whether agent `idx`'s radio changed at `tick` since `mark`: a frame
    /// arrived, or the peers it hears or the base's reach changed.
    pub(super) fn changed(
        &mut self,
        world: &World,
        agents: &[AgentSlot],
        idx: usize,
        tick: u64,
        mark: &Mark,
    ) -> bool {
        if self.links[idx].arrived != mark.arrived {
            return true;
        }
        self.ensure_reach(world, agents, tick);
        self.reach.base(idx) != mark.base || !self.heard(agents, idx).eq(mark.heard.iter().copied())
    }

    /// The radio in `/world` at `tick`.
    pub(super) fn state(&mut self, world: &World, agents: &[AgentSlot], tick: u64) -> RadioState {
        self.ensure_reach(world, agents, tick);
        let n = agents.len();
        let links = (0..n)
            .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
            .filter(|&(a, b)| self.reach.pair(a, b) && on_air(&agents[a]) && on_air(&agents[b]))
            .map(|(a, b)| [a as u32, b as u32])
            .collect();
        let base_reach = (0..n)
            .filter(|&a| self.reach.base(a) && on_air(&agents[a]))
            .map(|a| a as u32)
            .collect();
        RadioState {
            settings: self.settings,
            links,
            base_reach,
            counters: self.counters,
        }
    }
}
