//! The robot's side of `--comms radio` (docs/design.md#15-radio): its team
//! replica (every observation it knows, its own and its peers', and their
//! complex), what its radio tells it, and what it says by anti-entropy.
//!
//! At each decision the robot takes the frames that arrived and answers
//! with at most two messages, within the budget the sim reports:
//! - a [`TeamMessage::Digest`] of its set, when a peer came into hearing,
//!   when its set grew (at most every [`DIGEST_MIN_GAP`] ticks), or every
//!   [`DIGEST_PERIOD`] ticks while it hears anyone;
//! - the observations the latest digests of the peers it hears lack
//!   ([`ObservationSet::select_missing`]: round-robin over origins, oldest
//!   first). It then counts them as held by those peers, so it does not
//!   send them again at the next tick; a peer that lost the frame says so in
//!   its next digest.
//!
//! Everything here is a function of the answers in the order they came,
//! so a lockstep run in radio mode is a function of its seed.

use std::collections::BTreeMap;

use lcx_common::seal::observation_tag;
use lcx_proto::agent_api::{TeamFile, TeamSummary};
use lcx_proto::complex::{LandmarkComplex, LandmarkId, Simplex};
use lcx_proto::sim_api::{MAX_RADIO_MESSAGE_BYTES, RadioInbox, RadioLink, bitset_insert};
use lcx_proto::team::{ObservationSet, TeamError, TeamMessage, TeamObservation, VersionVector};

/// Fewest ticks between two digests sent because the set grew.
pub const DIGEST_MIN_GAP: u64 = 5;
/// Most ticks between two digests while a peer is heard.
pub const DIGEST_PERIOD: u64 = 20;
/// A peer's digest older than this many ticks is not answered (the peer
/// may have learned much since).
pub const DIGEST_FRESH: u64 = 50;
/// Bytes of an observations message besides its items.
const OBSERVATIONS_OVERHEAD: usize = r#"{"kind":"observations","items":[]}"#.len();

/// What the robot believes a peer holds.
#[derive(Debug, Clone)]
struct PeerView {
    have: VersionVector,
    /// The tick of the digest.
    heard_at: u64,
}

/// The team replica and the radio's state.
#[derive(Debug)]
pub struct Team {
    /// This robot's id (the origin of its own observations).
    origin: u64,
    /// Its token, which tags its own observations.
    token: Option<String>,
    /// Peers' observations that became new here since the last
    /// [`Team::take_new_from_peers`]: what this robot may carry to the base.
    new_from_peers: Vec<TeamObservation>,
    set: ObservationSet,
    /// The complex of `set`, grown as observations arrive.
    complex: LandmarkComplex,
    /// The complex's vertices as a bitset, and how much of its log it covers.
    vertex_bits: Vec<u32>,
    vertex_bits_upto: usize,
    /// Peers heard at the latest answer (sim ids).
    heard: Vec<u32>,
    /// The base was in reach at the latest answer.
    base: bool,
    /// Bytes the next act may carry.
    budget: u32,
    peers: BTreeMap<u32, PeerView>,
    /// Tick and set size of the last digest sent.
    last_digest: Option<(u64, usize)>,
    /// A peer came into hearing since the last digest.
    new_peer: bool,
    stats: TeamSummary,
}

impl Team {
    /// An empty replica for robot `origin` (whose token is `token`) with
    /// the radio the sim lent it.
    pub fn new(origin: u64, token: Option<String>, link: RadioLink) -> Self {
        Self {
            origin,
            token,
            new_from_peers: Vec::new(),
            set: ObservationSet::new(),
            complex: LandmarkComplex::new(),
            vertex_bits: Vec::new(),
            vertex_bits_upto: 0,
            heard: Vec::new(),
            base: false,
            budget: link.bytes_per_tick.saturating_mul(link.burst_ticks.max(1)),
            peers: BTreeMap::new(),
            last_digest: None,
            new_peer: false,
            stats: TeamSummary::default(),
        }
    }

    /// Whether the base station was in reach at the latest answer.
    pub fn base_in_reach(&self) -> bool {
        self.base
    }

    /// Whether the team replica holds landmark `id`.
    pub fn is_detected(&self, id: LandmarkId) -> bool {
        self.complex.contains_vertex(id)
    }

    /// The team replica's landmarks as a bitset, merged into `bits`.
    pub fn add_detected_bits(&mut self, bits: &mut Vec<u32>) {
        let log = self.complex.simplices();
        for s in &log[self.vertex_bits_upto.min(log.len())..] {
            if let Simplex::Vertex(id) = s {
                bitset_insert(&mut self.vertex_bits, *id);
            }
        }
        self.vertex_bits_upto = log.len();
        if bits.len() < self.vertex_bits.len() {
            bits.resize(self.vertex_bits.len(), 0);
        }
        for (b, v) in bits.iter_mut().zip(&self.vertex_bits) {
            *b |= v;
        }
    }

    /// Adds one of this robot's own observations (queued in the outbox as
    /// `seq`), tagged under its token when it has one
    /// ([`lcx_common::seal`]), so any peer can relay it to the server.
    pub fn record_own(&mut self, seq: u64, landmarks: &[LandmarkId], tick: Option<u64>) {
        let Ok(landmarks) = LandmarkComplex::validate_observation(landmarks) else {
            tracing::warn!(
                seq,
                "own observation not taken into the team replica: invalid"
            );
            return;
        };
        let tag = self
            .token
            .as_deref()
            .map(|token| observation_tag(token, self.origin, seq, &landmarks, tick));
        let obs = TeamObservation {
            origin: self.origin,
            seq,
            landmarks,
            tick,
            tag,
        };
        if let Err(e) = self.insert(obs) {
            tracing::warn!(error = %e, "own observation not taken into the team replica");
        }
    }

    fn insert(&mut self, obs: TeamObservation) -> Result<bool, TeamError> {
        let from_peer = obs.origin != self.origin;
        let kept = from_peer.then(|| obs.clone());
        let landmarks = obs.landmarks.clone();
        let new = self.set.insert(obs)?;
        if new {
            self.complex
                .insert_observation(&landmarks)
                .expect("the set validated the observation");
            self.stats.from_peers += u64::from(from_peer);
            self.new_from_peers.extend(kept);
        }
        Ok(new)
    }

    /// Peers' observations that became new here since the last call.
    pub fn take_new_from_peers(&mut self) -> Vec<TeamObservation> {
        std::mem::take(&mut self.new_from_peers)
    }

    /// Takes in what the radio heard since the previous answer.
    pub fn take_inbox(&mut self, inbox: RadioInbox) {
        let before = std::mem::take(&mut self.heard);
        let gained = inbox.heard.iter().filter(|p| !before.contains(p)).count();
        self.stats.contacts += gained as u64;
        self.new_peer |= gained > 0;
        self.stats.base_contacts += u64::from(inbox.base && !self.base);
        self.heard = inbox.heard;
        self.base = inbox.base;
        self.budget = inbox.budget;
        self.stats.refused += u64::from(inbox.refused);
        self.stats.overflowed += u64::from(inbox.overflowed);
        for frame in inbox.frames {
            self.stats.frames_received += 1;
            self.stats.bytes_received +=
                serde_json::to_vec(&frame.message).map_or(0, |v| v.len() as u64);
            match frame.message {
                TeamMessage::Digest { have } => {
                    let view = PeerView {
                        have,
                        heard_at: frame.tick,
                    };
                    self.peers.insert(frame.from, view);
                }
                TeamMessage::Observations { items } => self.take_observations(items),
            }
        }
    }

    fn take_observations(&mut self, items: Vec<TeamObservation>) {
        for obs in items {
            match self.insert(obs) {
                Ok(true) => {}
                Ok(false) => self.stats.duplicates += 1,
                Err(e) => {
                    self.stats.conflicts += 1;
                    tracing::debug!(error = %e, "an observation heard on the radio was refused");
                }
            }
        }
    }

    /// Counts a decision (for `decisions_at_base`).
    pub fn count_decision(&mut self) {
        self.stats.decisions_at_base += u64::from(self.base);
    }

    /// The messages for the act at `tick`, within the budget.
    pub fn outgoing(&mut self, tick: u64) -> Vec<TeamMessage> {
        if self.heard.is_empty() {
            return Vec::new();
        }
        let mut out = Vec::new();
        let mut budget = self.budget as usize;
        if self.digest_due(tick) {
            let digest = TeamMessage::Digest {
                have: self.set.version_vector(),
            };
            let cost = json_len(&digest);
            if cost <= budget {
                budget -= cost;
                self.last_digest = Some((tick, self.set.len()));
                self.new_peer = false;
                self.sent(cost);
                out.push(digest);
            }
        }
        if let Some(items) = self.answer_digests(tick, budget) {
            let message = TeamMessage::Observations { items };
            self.sent(json_len(&message));
            out.push(message);
        }
        out
    }

    fn digest_due(&self, tick: u64) -> bool {
        match self.last_digest {
            None => true,
            Some((at, len)) => {
                let since = tick.saturating_sub(at);
                self.new_peer
                    || since >= DIGEST_PERIOD
                    || (len != self.set.len() && since >= DIGEST_MIN_GAP)
            }
        }
    }

    /// What the fresh digests of the peers heard lack, within `budget`
    /// bytes; counted as held by those peers from now on.
    fn answer_digests(&mut self, tick: u64, budget: usize) -> Option<Vec<TeamObservation>> {
        let room = budget
            .min(MAX_RADIO_MESSAGE_BYTES)
            .checked_sub(OBSERVATIONS_OVERHEAD)?;
        let fresh: Vec<u32> = self
            .heard
            .iter()
            .copied()
            .filter(|p| {
                self.peers
                    .get(p)
                    .is_some_and(|v| tick.saturating_sub(v.heard_at) <= DIGEST_FRESH)
            })
            .collect();
        let needs: Vec<&VersionVector> = fresh.iter().map(|p| &self.peers[p].have).collect();
        // +1: the last item has no comma after it
        let items = self.set.select_missing(&needs, room + 1);
        if items.is_empty() {
            return None;
        }
        for p in &fresh {
            let view = self.peers.get_mut(p).expect("fresh peers have a view");
            for o in &items {
                view.have.advance(o.origin, o.seq);
            }
        }
        Some(items)
    }

    fn sent(&mut self, bytes: usize) {
        self.stats.messages_sent += 1;
        self.stats.bytes_sent += bytes as u64;
    }

    /// The replica's simplex counts.
    pub fn counts(&self) -> [u64; 3] {
        self.complex.counts()
    }

    /// The summary's `team` part.
    pub fn summary(&self) -> TeamSummary {
        TeamSummary {
            observations: self.set.len() as u64,
            counts: self.complex.counts(),
            ..self.stats.clone()
        }
    }

    /// The `--team-out` file.
    pub fn file(&self) -> TeamFile {
        TeamFile {
            agent: self.origin,
            observations: self.set.iter().collect(),
            counts: self.complex.counts(),
        }
    }
}

fn json_len(message: &TeamMessage) -> usize {
    serde_json::to_vec(message).map_or(usize::MAX, |v| v.len())
}

#[cfg(test)]
mod tests;
