//! The outbox of unacknowledged observations and the local replica of the
//! complex: a plain state machine, with no network and no runtime (the
//! [`crate::uplink`] task drives it against the server).
//!
//! Guarantees:
//! - every queued observation gets a per-agent sequence number and stays in
//!   the outbox until an acknowledgement of a request that carried it
//!   arrives; the server counts `(agent, seq)` once however often it is
//!   resent, so resending after a lost answer is safe;
//! - a flush sends *all* pending observations in one `POST /v1/observations`
//!   with `since` = the replica's version ([`Outbox::batch`]); the answer's
//!   `update` is applied to the replica ([`Outbox::acknowledge`]; fed only by
//!   server deltas, it keeps the server's log order, so its version means the
//!   same as the server's);
//! - a `409` (our `since` is ahead of the server: it lost or replaced its
//!   state), an answer whose version is behind the replica, or a delta with a
//!   gap makes the replica resync from version 0 (`GET /complex?since=0`).
//!
//! Bounded memory: at most [`OUTBOX_CAP`] (= `MAX_BATCH_OBSERVATIONS`, 1024)
//! observations of at most 24 landmarks each are pending, so one request
//! always carries the whole outbox. When the outbox is full, a new
//! observation is
//! - dropped as redundant when its landmark set equals a pending
//!   observation's, or all of its faces are already in the replica (it could
//!   add nothing to the complex; it is counted in
//!   `observations_dropped_redundant`);
//! - otherwise refused ([`PushOutcome::Full`], counted in
//!   `observations_refused_full`), and the agent masks the observe action
//!   until an acknowledgement frees room.
//!
//! The replica holds at most [`MAX_REPLICA_SIMPLICES`], the first of the
//! server's log: a server that claims more is paged no further.
//!
//! Nothing acknowledged is ever lost (it is on the server), and nothing
//! that entered the outbox leaves it unacknowledged.

use std::borrow::Cow;
use std::collections::{HashMap, VecDeque};

use lcx_proto::agent_api::ServerCondition;
use lcx_proto::complex::{ComplexError, Delta, LandmarkComplex, LandmarkId, MAX_DIM, Simplex};
use lcx_proto::server_api::{
    MAX_BATCH_OBSERVATIONS, Observation, ObservationAck, ObservationBatch,
};

/// Most pending observations.
pub const OUTBOX_CAP: usize = MAX_BATCH_OBSERVATIONS;

/// Most simplices the replica holds: 1,048,576, about 90 MB of replica (90
/// bytes a simplex, homology included), 2.6 times the largest complex the
/// project has built (395,000 simplices, by a probe; a 4-agent soak's is
/// 28,000). It takes the first of the server's log up to there, in log
/// order (a prefix, like any replica), and pulls no further: a server that
/// claims an endless complex cannot grow the agent without bound.
pub const MAX_REPLICA_SIMPLICES: u64 = 1 << 20;

/// `delta` cut at [`MAX_REPLICA_SIMPLICES`] (the part before the cap of a
/// well-formed delta; one that is not is left for `apply_delta` to refuse),
/// and whether it was cut.
fn within_cap(delta: &Delta) -> (Cow<'_, Delta>, bool) {
    let well_formed = delta.to >= delta.from
        && usize::try_from(delta.to - delta.from).is_ok_and(|n| n == delta.simplices.len());
    if !well_formed || delta.to <= MAX_REPLICA_SIMPLICES {
        return (Cow::Borrowed(delta), false);
    }
    let to = MAX_REPLICA_SIMPLICES.max(delta.from);
    let keep = (to - delta.from) as usize;
    let cut = Delta {
        from: delta.from,
        to,
        simplices: delta.simplices[..keep].to_vec(),
    };
    (Cow::Owned(cut), true)
}

/// What happened to an observation offered to the outbox.
#[derive(Debug, PartialEq, Eq)]
pub enum PushOutcome {
    /// Queued with this sequence number.
    Queued(u64),
    /// Outbox full and the observation could add nothing: not queued.
    Redundant,
    /// Outbox full: not queued; stop observing until acknowledged.
    Full,
    /// Not a valid observation (too many landmarks or an id out of range).
    Invalid(ComplexError),
}

/// What an acknowledgement did.
#[derive(Debug, PartialEq, Eq)]
pub struct AckOutcome {
    /// Observations removed from the outbox.
    pub acked: usize,
    /// Simplices the replica gained.
    pub replica_added: [u64; 3],
    /// The replica must be rebuilt from version 0.
    pub needs_resync: bool,
    /// Why the answer's update was not applied (it marked the resync).
    pub update_refused: Option<UpdateRefused>,
}

/// Why an update was not applied to the replica (and the replica is to be
/// rebuilt from version 0).
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum UpdateRefused {
    /// The ack's version is behind the replica, or its update does not
    /// start at the request's `since`.
    #[error(
        "the answer's version {version} (update from {from}) does not follow the replica's {have}"
    )]
    WrongVersion { version: u64, from: u64, have: u64 },
    /// The delta does not apply to the replica.
    #[error("the server's update does not apply to the replica")]
    BadDelta(#[source] ComplexError),
}

impl UpdateRefused {
    /// The condition it reports.
    pub fn condition(&self) -> ServerCondition {
        match self {
            UpdateRefused::WrongVersion { .. } => ServerCondition::WrongVersion,
            UpdateRefused::BadDelta(_) => ServerCondition::BadDelta,
        }
    }
}

/// Observations waiting for an acknowledgement, plus the local replica.
#[derive(Debug)]
pub struct Outbox {
    agent: u64,
    next_seq: u64,
    cap: usize,
    pending: VecDeque<Observation>,
    /// Landmark -> number of pending observations holding it.
    pending_landmarks: HashMap<LandmarkId, u32>,
    /// Landmark set -> number of pending observations with exactly that set.
    pending_sets: HashMap<Vec<LandmarkId>, u32>,
    replica: LandmarkComplex,
    /// The replica's vertices as a bitset, kept up to date incrementally
    /// (the replica log only grows; a reset starts it again) so that a hold
    /// request does not walk the whole log.
    replica_vertex_bits: Vec<u32>,
    /// How much of the replica log `replica_vertex_bits` covers.
    replica_vertex_bits_upto: usize,
    needs_resync: bool,
    /// Why the replica is to be rebuilt.
    resync_cause: Option<ServerCondition>,
    /// The server said it holds changes past the last page it sent (an
    /// answer carries at most `MAX_DELTA_SIMPLICES`): pull the rest.
    behind: bool,
    acked_total: u64,
    /// Highest sequence number ever put in a request.
    highest_sent: u64,
}

impl Outbox {
    /// An empty outbox for `agent` with the default cap.
    pub fn new(agent: u64) -> Self {
        Self::with_cap(agent, OUTBOX_CAP)
    }

    /// An empty outbox with a smaller cap (at most [`OUTBOX_CAP`]; for tests).
    pub fn with_cap(agent: u64, cap: usize) -> Self {
        Self {
            agent,
            next_seq: 1,
            cap: cap.clamp(1, OUTBOX_CAP),
            pending: VecDeque::new(),
            pending_landmarks: HashMap::new(),
            pending_sets: HashMap::new(),
            replica: LandmarkComplex::new(),
            replica_vertex_bits: Vec::new(),
            replica_vertex_bits_upto: 0,
            needs_resync: false,
            resync_cause: None,
            behind: false,
            acked_total: 0,
            highest_sent: 0,
        }
    }

    pub fn agent(&self) -> u64 {
        self.agent
    }
    pub fn cap(&self) -> usize {
        self.cap
    }
    pub fn pending_len(&self) -> usize {
        self.pending.len()
    }
    pub fn is_full(&self) -> bool {
        self.pending.len() >= self.cap
    }
    pub fn pending(&self) -> impl Iterator<Item = &Observation> {
        self.pending.iter()
    }
    pub fn replica(&self) -> &LandmarkComplex {
        &self.replica
    }
    /// The replica holds [`MAX_REPLICA_SIMPLICES`] and takes no more.
    pub fn replica_full(&self) -> bool {
        self.replica.version() >= MAX_REPLICA_SIMPLICES
    }
    /// The replica is a prefix of the server's complex and the server has
    /// said so: the uplink pulls the rest with `GET /complex?since=V`.
    pub fn is_behind(&self) -> bool {
        self.behind && !self.needs_resync
    }
    pub fn needs_resync(&self) -> bool {
        self.needs_resync
    }
    /// Why the replica is to be rebuilt, while it is.
    pub fn resync_cause(&self) -> Option<ServerCondition> {
        self.resync_cause.filter(|_| self.needs_resync)
    }
    pub fn acked_total(&self) -> u64 {
        self.acked_total
    }
    /// The next sequence number to be given out.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Detected for the encoder: in the replica or in one of this agent's
    /// pending observations.
    pub fn is_detected(&self, id: LandmarkId) -> bool {
        self.replica.contains_vertex(id) || self.pending_landmarks.contains_key(&id)
    }

    /// Every detected landmark (see [`Self::is_detected`]) as a bitset for
    /// the sim's `known_landmarks`.
    pub fn detected_bitset(&mut self) -> Vec<u32> {
        let log = self.replica.simplices();
        for s in &log[self.replica_vertex_bits_upto.min(log.len())..] {
            if let Simplex::Vertex(id) = s {
                lcx_proto::sim_api::bitset_insert(&mut self.replica_vertex_bits, *id);
            }
        }
        self.replica_vertex_bits_upto = log.len();
        let mut bits = self.replica_vertex_bits.clone();
        for id in self.pending_landmarks.keys() {
            lcx_proto::sim_api::bitset_insert(&mut bits, *id);
        }
        bits
    }

    /// Whether every face (up to dimension 2) of the observation (sorted
    /// ids, each once) is in the replica.
    pub fn known_to_replica(&self, ids: &[LandmarkId]) -> bool {
        let k = ids.len();
        match k {
            0 => true,
            1 => self.replica.contains_vertex(ids[0]),
            2 => self.replica.contains(&Simplex::Edge(ids[0], ids[1])),
            _ => {
                debug_assert_eq!(MAX_DIM, 2);
                (0..k).all(|i| {
                    (i + 1..k).all(|j| {
                        (j + 1..k).all(|l| {
                            self.replica
                                .contains(&Simplex::Triangle(ids[i], ids[j], ids[l]))
                        })
                    })
                })
            }
        }
    }

    /// Offers one observation (landmark ids in any order).
    pub fn push(&mut self, landmarks: &[LandmarkId]) -> PushOutcome {
        self.push_at(landmarks, None)
    }

    /// [`Outbox::push`] of an observation made at sim tick `tick`.
    pub fn push_at(&mut self, landmarks: &[LandmarkId], tick: Option<u64>) -> PushOutcome {
        let ids = match LandmarkComplex::validate_observation(landmarks) {
            Ok(ids) => ids,
            Err(e) => return PushOutcome::Invalid(e),
        };
        if self.is_full() {
            if self.pending_sets.contains_key(&ids) || self.known_to_replica(&ids) {
                return PushOutcome::Redundant;
            }
            return PushOutcome::Full;
        }
        let seq = self.next_seq;
        self.next_seq += 1;
        for &id in &ids {
            *self.pending_landmarks.entry(id).or_insert(0) += 1;
        }
        *self.pending_sets.entry(ids.clone()).or_insert(0) += 1;
        self.pending.push_back(Observation {
            seq,
            landmarks: ids,
            tick,
        });
        PushOutcome::Queued(seq)
    }

    /// The request that flushes the outbox: every pending observation, `since`
    /// = the replica's version. `None` when nothing is pending.
    pub fn batch(&self, batch_no: u64) -> Option<ObservationBatch> {
        if self.pending.is_empty() {
            return None;
        }
        Some(ObservationBatch {
            agent: self.agent,
            batch: batch_no,
            since: self.replica.version(),
            observations: self.pending.iter().cloned().collect(),
        })
    }

    /// Records that a request carried sequence numbers up to `up_to`;
    /// returns the previous highest (observations at or below it are resends).
    pub fn mark_sent(&mut self, up_to: u64) -> u64 {
        let prev = self.highest_sent;
        self.highest_sent = self.highest_sent.max(up_to);
        prev
    }

    /// Applies the acknowledgement of a request whose highest sequence number
    /// was `up_to_seq` and whose `since` was `since`.
    pub fn acknowledge(&mut self, up_to_seq: u64, since: u64, ack: &ObservationAck) -> AckOutcome {
        let mut acked = 0;
        while self.pending.front().is_some_and(|o| o.seq <= up_to_seq) {
            let o = self.pending.pop_front().expect("front exists");
            for id in &o.landmarks {
                if let Some(n) = self.pending_landmarks.get_mut(id) {
                    *n -= 1;
                    if *n == 0 {
                        self.pending_landmarks.remove(id);
                    }
                }
            }
            if let Some(n) = self.pending_sets.get_mut(&o.landmarks) {
                *n -= 1;
                if *n == 0 {
                    self.pending_sets.remove(&o.landmarks);
                }
            }
            acked += 1;
        }
        self.acked_total += acked as u64;
        let mut replica_added = [0; 3];
        let have = self.replica.version();
        let refused = if since != have || ack.version < have || ack.update.from != since {
            // The replica changed under the request (cannot happen with one
            // request in flight) or the server went back in time.
            Some(UpdateRefused::WrongVersion {
                version: ack.version,
                from: ack.update.from,
                have,
            })
        } else {
            let (update, cut) = within_cap(&ack.update);
            match self.replica.apply_delta(&update) {
                Ok(a) => {
                    replica_added = a.new;
                    self.behind = ack.more && !cut;
                    None
                }
                Err(e) => Some(UpdateRefused::BadDelta(e)),
            }
        };
        if let Some(r) = &refused {
            self.mark_resync(r.condition());
        }
        AckOutcome {
            acked,
            replica_added,
            needs_resync: self.needs_resync,
            update_refused: refused,
        }
    }

    /// Marks the replica stale (e.g. after a 409), for `cause`.
    pub fn mark_resync(&mut self, cause: ServerCondition) {
        self.needs_resync = true;
        self.resync_cause = Some(cause);
    }

    /// Replaces the replica with the one built from `delta` (which must
    /// start at 0); `more` says the server has changes after it.
    pub fn reset_replica(&mut self, delta: &Delta, more: bool) -> Result<(), ComplexError> {
        let (delta, cut) = within_cap(delta);
        let more = more && !cut;
        let mut fresh = LandmarkComplex::new();
        fresh.apply_delta(&delta)?;
        self.replica = fresh;
        self.replica_vertex_bits.clear();
        self.replica_vertex_bits_upto = 0;
        self.needs_resync = false;
        self.resync_cause = None;
        self.behind = more;
        Ok(())
    }

    /// Applies one page pulled with `GET /complex?since=V`; a page that
    /// does not fit the replica marks it for a rebuild from version 0.
    pub fn apply_page(&mut self, delta: &Delta, more: bool) -> Result<[u64; 3], UpdateRefused> {
        let (delta, cut) = within_cap(delta);
        match self.replica.apply_delta(&delta) {
            Ok(added) => {
                self.behind = more && !cut;
                Ok(added.new)
            }
            Err(e) => {
                let refused = UpdateRefused::BadDelta(e);
                self.mark_resync(refused.condition());
                Err(refused)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcx_proto::server_api::DimCounts;

    #[test]
    fn detected_bitset_follows_the_replica_and_the_pending_observations() {
        use lcx_proto::sim_api::bitset_contains;
        let mut ob = Outbox::new(1);
        let mut server = LandmarkComplex::new();
        server.insert_observation(&[1, 2]).unwrap();
        ob.reset_replica(&server.delta_since(0), false).unwrap();
        ob.push(&[40, 41]);
        let bits = ob.detected_bitset();
        for id in [1, 2, 40, 41] {
            assert!(bitset_contains(&bits, id), "{id}");
        }
        assert!(!bitset_contains(&bits, 3));
        // the replica grows: the cached part is extended, not rebuilt wrong
        server.insert_observation(&[3, 70]).unwrap();
        ob.reset_replica(&server.delta_since(0), false).unwrap();
        let bits = ob.detected_bitset();
        assert!(
            [1, 2, 3, 70, 40]
                .iter()
                .all(|id| bitset_contains(&bits, *id))
        );
        // a replica replaced by a smaller one forgets what it no longer holds
        let mut other = LandmarkComplex::new();
        other.insert_observation(&[9]).unwrap();
        ob.reset_replica(&other.delta_since(0), false).unwrap();
        let bits = ob.detected_bitset();
        assert!(bitset_contains(&bits, 9) && bitset_contains(&bits, 40));
        assert!(![1, 2, 3, 70].iter().any(|id| bitset_contains(&bits, *id)));
    }

    fn ack_for(server: &mut LandmarkComplex, batch: &ObservationBatch) -> ObservationAck {
        let mut added = [0u64; 3];
        for o in &batch.observations {
            let a = server.insert_observation(&o.landmarks).unwrap();
            for (sum, n) in added.iter_mut().zip(a.new) {
                *sum += n;
            }
        }
        ObservationAck {
            version: server.version(),
            accepted: batch.observations.len() as u64,
            duplicates: 0,
            added: DimCounts::from(added),
            update: server.delta_since(batch.since),
            more: false,
        }
    }

    #[test]
    fn seqs_batches_and_acks() {
        let mut ob = Outbox::new(7);
        assert_eq!(ob.push(&[3, 1, 2]), PushOutcome::Queued(1));
        assert_eq!(ob.push(&[]), PushOutcome::Queued(2));
        assert!(ob.is_detected(1) && !ob.is_detected(9));
        let b = ob.batch(1).unwrap();
        assert_eq!(b.agent, 7);
        assert_eq!(b.since, 0);
        assert_eq!(b.observations[0].landmarks, vec![1, 2, 3]);
        // another push while the request is in flight stays pending
        assert_eq!(ob.push(&[9]), PushOutcome::Queued(3));
        let mut server = LandmarkComplex::new();
        let ack = ack_for(&mut server, &b);
        let out = ob.acknowledge(2, 0, &ack);
        assert_eq!(out.acked, 2);
        assert!(!out.needs_resync);
        assert_eq!(ob.pending_len(), 1);
        assert_eq!(ob.replica(), &server);
        assert!(ob.is_detected(1) && ob.is_detected(9));
        assert_eq!(ob.batch(2).unwrap().since, server.version());
    }

    #[test]
    fn full_outbox_drops_redundant_and_refuses_the_rest() {
        let mut ob = Outbox::with_cap(1, 3);
        for i in 0..3 {
            assert!(matches!(ob.push(&[i, i + 10]), PushOutcome::Queued(_)));
        }
        assert!(ob.is_full());
        assert_eq!(ob.push(&[11, 1]), PushOutcome::Redundant);
        assert_eq!(ob.push(&[5]), PushOutcome::Full);
        assert_eq!(ob.pending_len(), 3);
        // after an ack, things in the replica are redundant while full
        let b = ob.batch(1).unwrap();
        let mut server = LandmarkComplex::new();
        let ack = ack_for(&mut server, &b);
        ob.acknowledge(3, 0, &ack);
        for i in 0..3 {
            ob.push(&[i + 20]);
        }
        assert!(ob.is_full());
        assert_eq!(ob.push(&[0, 10]), PushOutcome::Redundant);
        assert_eq!(ob.push(&[0]), PushOutcome::Redundant);
        assert_eq!(ob.push(&[0, 11]), PushOutcome::Full);
        assert_eq!(ob.next_seq(), 7);
    }

    #[test]
    fn invalid_observations_are_not_queued() {
        let mut ob = Outbox::new(1);
        let many: Vec<u32> = (0..65).collect();
        assert!(matches!(ob.push(&many), PushOutcome::Invalid(_)));
        assert_eq!(ob.pending_len(), 0);
    }

    #[test]
    fn server_going_back_in_time_triggers_resync() {
        let mut ob = Outbox::new(1);
        ob.push(&[1, 2]);
        let b = ob.batch(1).unwrap();
        let mut server = LandmarkComplex::new();
        ob.acknowledge(1, 0, &ack_for(&mut server, &b));
        assert_eq!(ob.replica().version(), 3);
        ob.push(&[4]);
        let b = ob.batch(2).unwrap();
        // a fresh server that knows nothing
        let mut fresh = LandmarkComplex::new();
        let mut ack = ack_for(&mut fresh, &b);
        ack.update = fresh.delta_since(0);
        let out = ob.acknowledge(2, b.since, &ack);
        assert!(out.needs_resync);
        assert_eq!(ob.pending_len(), 0);
        ob.reset_replica(&fresh.delta_since(0), false).unwrap();
        assert_eq!(ob.replica(), &fresh);
        assert!(!ob.needs_resync());
    }

    #[test]
    fn deltas_past_the_replica_cap_keep_their_prefix() {
        use lcx_proto::complex::Simplex;
        let vertices = |from: u64, to: u64| Delta {
            from,
            to,
            simplices: (from..to).map(|i| Simplex::Vertex(i as u32)).collect(),
        };
        let cap = MAX_REPLICA_SIMPLICES;
        let mut ob = Outbox::new(1);
        ob.reset_replica(&vertices(0, cap - 2), true).unwrap();
        assert!(ob.is_behind() && !ob.replica_full());
        // a page past the cap: its first two simplices are taken, and no more is pulled
        ob.apply_page(&vertices(cap - 2, cap + 5), true).unwrap();
        assert_eq!(ob.replica().version(), cap);
        assert!(ob.replica_full() && !ob.is_behind() && !ob.needs_resync());
        // an ack's update from the cap on is taken as nothing, and is no reason to resync
        ob.push(&[7]);
        let b = ob.batch(1).unwrap();
        let ack = ObservationAck {
            version: cap + 10,
            accepted: 1,
            duplicates: 0,
            added: DimCounts::default(),
            update: vertices(cap, cap + 10),
            more: true,
        };
        let out = ob.acknowledge(1, b.since, &ack);
        assert_eq!((out.acked, out.needs_resync), (1, false));
        assert_eq!(ob.replica().version(), cap);
        assert!(!ob.is_behind());
        // a resync from a server past the cap keeps the first `cap` simplices
        ob.reset_replica(&vertices(0, cap + 3), true).unwrap();
        assert_eq!(ob.replica().version(), cap);
        assert!(!ob.is_behind());
        // a malformed delta past the cap is still refused whole
        let mut bad = vertices(cap, cap + 3);
        bad.to += 1;
        assert!(ob.apply_page(&bad, false).is_err() && ob.needs_resync());
    }
}
