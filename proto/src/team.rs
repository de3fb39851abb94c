//! The team's knowledge when robots share it by radio
//! (docs/design.md#15-radio): a grow-only set of observations keyed by
//! `(origin, seq)`, the version vector that sums it up, and the two
//! anti-entropy messages replicas exchange when they meet.
//!
//! The set is a state-based CRDT. Merging is set union, so it is
//! idempotent, commutative and associative, whatever order, duplication or
//! partition the radio delivers observations in. A replica's complex is a
//! function of its set alone ([`ObservationSet::complex`]): two replicas
//! holding the same observations hold the same simplices and the same Betti
//! numbers.
//!
//! Anti-entropy: a robot that hears peers broadcasts a [`TeamMessage::Digest`]
//! (its version vector); a robot that holds observations a digest lacks
//! broadcasts them in [`TeamMessage::Observations`], chosen by
//! [`ObservationSet::select_missing`] within its radio budget.
//!
//! A robot in reach of the base hands the server what its peers gave it
//! ([`RelayBatch`], `POST /v1/relay`); each observation carries its maker's
//! tag, so the server stores only what its maker made.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::complex::{ComplexError, LandmarkComplex, LandmarkId};
use crate::server_api::{MAX_AGENT_ID, MAX_SEQ, MAX_TICK};

/// Most observations one [`TeamMessage::Observations`] carries.
pub const MAX_MESSAGE_OBSERVATIONS: usize = 256;
/// Most origins one [`VersionVector`] names (the sim's agent limit is far below).
pub const MAX_DIGEST_ORIGINS: usize = 4096;

/// One observation as the team carries it: the robot that made it, its
/// place in that robot's sequence (from 1), its landmarks (sorted, each
/// once) and the tick it was made at.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeamObservation {
    pub origin: u64,
    pub seq: u64,
    pub landmarks: Vec<LandmarkId>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tick: Option<u64>,
    /// Its maker's tag (`lcx_common::seal`): lets any robot relay it to a
    /// server that checks tokens. At most [`MAX_TAG_LEN`] hex digits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tag: Option<String>,
}

/// Longest tag an observation may carry, hex digits.
pub const MAX_TAG_LEN: usize = 64;

impl TeamObservation {
    /// Bytes this observation adds to an [`TeamMessage::Observations`]
    /// message on the wire (its JSON and the comma before it).
    pub fn wire_len(&self) -> usize {
        let digits = |v: u64| v.checked_ilog10().unwrap_or(0) as usize + 1;
        // {"origin":O,"seq":S,"landmarks":[a,b],"tick":T},
        let mut n = r#"{"origin":,"seq":,"landmarks":[]}"#.len() + 1;
        n += digits(self.origin) + digits(self.seq);
        n += self
            .landmarks
            .iter()
            .map(|&l| digits(u64::from(l)) + 1)
            .sum::<usize>()
            .saturating_sub(1);
        if let Some(t) = self.tick {
            n += r#","tick":"#.len() + digits(t);
        }
        if let Some(tag) = &self.tag {
            n += r#","tag":"""#.len() + tag.len();
        }
        n
    }
}

/// Highest seq held without a gap, per origin: origin `o` at `s` means the
/// replica holds `o`'s seqs `1..=s` (it may hold later ones too). On the
/// wire a list of `[origin, seq]` pairs in origin order.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "Vec<[u64; 2]>", into = "Vec<[u64; 2]>")]
pub struct VersionVector(BTreeMap<u64, u64>);

impl VersionVector {
    /// The highest gap-free seq held of `origin` (0: none).
    pub fn get(&self, origin: u64) -> u64 {
        self.0.get(&origin).copied().unwrap_or(0)
    }

    /// The origins named, with their seqs, in origin order.
    pub fn iter(&self) -> impl Iterator<Item = (u64, u64)> + '_ {
        self.0.iter().map(|(&o, &s)| (o, s))
    }

    /// Origins named.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Counts `origin`'s `seq` as held when it extends the gap-free prefix
    /// (what a sender assumes of a peer it just sent `seq` to; the peer's
    /// next digest corrects it if the frame was lost).
    pub fn advance(&mut self, origin: u64, seq: u64) {
        if seq == self.get(origin).saturating_add(1) {
            self.0.insert(origin, seq);
        }
    }

    /// Whether every observation this vector counts is also counted by `other`.
    pub fn is_covered_by(&self, other: &VersionVector) -> bool {
        self.iter().all(|(o, s)| other.get(o) >= s)
    }
}

impl From<Vec<[u64; 2]>> for VersionVector {
    fn from(pairs: Vec<[u64; 2]>) -> Self {
        let mut map = BTreeMap::new();
        for [origin, seq] in pairs {
            let held = map.entry(origin).or_insert(0);
            *held = seq.max(*held);
        }
        Self(map)
    }
}

impl From<VersionVector> for Vec<[u64; 2]> {
    fn from(v: VersionVector) -> Self {
        v.0.into_iter().map(|(o, s)| [o, s]).collect()
    }
}

/// What robots say to each other over the radio.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TeamMessage {
    /// "This is what I hold": peers answer with what it lacks.
    Digest { have: VersionVector },
    /// Observations a peer's digest lacked (at most [`MAX_MESSAGE_OBSERVATIONS`]).
    Observations { items: Vec<TeamObservation> },
}

impl TeamMessage {
    /// Checks the limits a receiver holds a message to.
    pub fn validate(&self) -> Result<(), TeamError> {
        match self {
            TeamMessage::Digest { have } if have.len() > MAX_DIGEST_ORIGINS => {
                Err(TeamError::TooLarge {
                    what: "digest origins",
                    got: have.len(),
                    max: MAX_DIGEST_ORIGINS,
                })
            }
            TeamMessage::Observations { items } if items.len() > MAX_MESSAGE_OBSERVATIONS => {
                Err(TeamError::TooLarge {
                    what: "observations in one message",
                    got: items.len(),
                    max: MAX_MESSAGE_OBSERVATIONS,
                })
            }
            _ => Ok(()),
        }
    }
}

/// `POST /v1/relay`: observations other robots made, carried to the server
/// by `relayer` (radio mode: a robot at the base hands over what its peers
/// gave it). Each carries its maker's tag; a server with tokens stores only
/// those whose tag checks out under their maker's token.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RelayBatch {
    /// The robot that carries them (its token authorizes the request).
    pub relayer: u64,
    /// At least one, at most [`MAX_BATCH_OBSERVATIONS`](crate::server_api::MAX_BATCH_OBSERVATIONS).
    pub observations: Vec<TeamObservation>,
}

/// `POST /v1/relay` answer, sent once the new ones are committed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RelayAck {
    /// The complex's version after this batch.
    pub version: u64,
    /// Observations that were new.
    pub accepted: u64,
    /// Observations the server held already.
    pub duplicates: u64,
    /// Observations not stored: no tag, a tag that is not their maker's, a
    /// maker with no token, or another observation under the same
    /// `(origin, seq)`. Resending them changes nothing.
    pub refused: u64,
}

/// An observation a replica cannot take.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TeamError {
    #[error("observation ({origin}, {seq}) arrived twice with different landmarks")]
    Conflict { origin: u64, seq: u64 },
    #[error(
        "observation ({origin}, {seq}): origin, seq and tick must be in 0..={MAX_AGENT_ID}, 1..={MAX_SEQ} and 0..={MAX_TICK}"
    )]
    OutOfRange { origin: u64, seq: u64 },
    #[error("observation ({origin}, {seq}): {source}")]
    Landmarks {
        origin: u64,
        seq: u64,
        source: ComplexError,
    },
    #[error("observation ({origin}, {seq}): a tag is at most {MAX_TAG_LEN} hex digits")]
    BadTag { origin: u64, seq: u64 },
    #[error("{got} {what}, at most {max}")]
    TooLarge {
        what: &'static str,
        got: usize,
        max: usize,
    },
}

/// One origin's observations held, by seq.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
struct OriginLog {
    held: BTreeMap<u64, Held>,
    /// Seqs `1..=contiguous` are all held.
    contiguous: u64,
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct Held {
    landmarks: Vec<LandmarkId>,
    tick: Option<u64>,
    tag: Option<String>,
}

/// A grow-only set of observations keyed by `(origin, seq)`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ObservationSet {
    origins: BTreeMap<u64, OriginLog>,
    len: usize,
}

impl ObservationSet {
    pub fn new() -> Self {
        Self::default()
    }

    /// Observations held.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn contains(&self, origin: u64, seq: u64) -> bool {
        self.origins
            .get(&origin)
            .is_some_and(|log| log.held.contains_key(&seq))
    }

    /// Adds `obs`; `Ok(true)` if it was not held yet, `Ok(false)` for a
    /// duplicate. The same `(origin, seq)` with other landmarks is refused
    /// and the one held is kept.
    pub fn insert(&mut self, obs: TeamObservation) -> Result<bool, TeamError> {
        let (origin, seq) = (obs.origin, obs.seq);
        if origin > MAX_AGENT_ID
            || seq == 0
            || seq > MAX_SEQ
            || obs.tick.is_some_and(|t| t > MAX_TICK)
        {
            return Err(TeamError::OutOfRange { origin, seq });
        }
        let tag_ok =
            |t: &String| t.len() <= MAX_TAG_LEN && t.bytes().all(|b| b.is_ascii_hexdigit());
        if !obs.tag.as_ref().is_none_or(tag_ok) {
            return Err(TeamError::BadTag { origin, seq });
        }
        let landmarks =
            LandmarkComplex::validate_observation(&obs.landmarks).map_err(|source| {
                TeamError::Landmarks {
                    origin,
                    seq,
                    source,
                }
            })?;
        let log = self.origins.entry(origin).or_default();
        if let Some(held) = log.held.get(&seq) {
            return if held.landmarks == landmarks {
                Ok(false)
            } else {
                Err(TeamError::Conflict { origin, seq })
            };
        }
        log.held.insert(
            seq,
            Held {
                landmarks,
                tick: obs.tick,
                tag: obs.tag,
            },
        );
        while log.held.contains_key(&(log.contiguous + 1)) {
            log.contiguous += 1;
        }
        self.len += 1;
        Ok(true)
    }

    /// Adds every observation of `other`; returns how many were new. Stops
    /// at the first conflict (what was added before it stays).
    pub fn merge(&mut self, other: &ObservationSet) -> Result<usize, TeamError> {
        let mut added = 0;
        for obs in other.iter() {
            added += usize::from(self.insert(obs)?);
        }
        Ok(added)
    }

    /// Every observation, in `(origin, seq)` order.
    pub fn iter(&self) -> impl Iterator<Item = TeamObservation> + '_ {
        self.origins.iter().flat_map(|(&origin, log)| {
            log.held.iter().map(move |(&seq, held)| TeamObservation {
                origin,
                seq,
                landmarks: held.landmarks.clone(),
                tick: held.tick,
                tag: held.tag.clone(),
            })
        })
    }

    /// The observations of `origin` after seq `after`, in seq order.
    pub fn of_origin_after(
        &self,
        origin: u64,
        after: u64,
    ) -> impl Iterator<Item = TeamObservation> + '_ {
        self.origins.get(&origin).into_iter().flat_map(move |log| {
            log.held
                .range(after.saturating_add(1)..)
                .map(move |(&seq, held)| TeamObservation {
                    origin,
                    seq,
                    landmarks: held.landmarks.clone(),
                    tick: held.tick,
                    tag: held.tag.clone(),
                })
        })
    }

    /// This set's version vector (origins with no gap-free prefix are left out).
    pub fn version_vector(&self) -> VersionVector {
        VersionVector(
            self.origins
                .iter()
                .filter(|(_, log)| log.contiguous > 0)
                .map(|(&o, log)| (o, log.contiguous))
                .collect(),
        )
    }

    /// How many held observations a replica with version vector `theirs` may lack.
    pub fn missing_count(&self, theirs: &VersionVector) -> usize {
        self.origins
            .iter()
            .map(|(&o, log)| log.held.range(theirs.get(o).saturating_add(1)..).count())
            .sum()
    }

    /// What to broadcast to peers whose digests are `needs`: observations
    /// some of them lack, within `budget` wire bytes (see
    /// [`TeamObservation::wire_len`]) and [`MAX_MESSAGE_OBSERVATIONS`].
    ///
    /// The rule is round-robin over origins, lowest seq first within each:
    /// every origin's gap-free prefix at the receivers grows by one per
    /// round, so their version vectors advance and no robot's observations
    /// wait behind another's long backlog.
    pub fn select_missing(&self, needs: &[&VersionVector], budget: usize) -> Vec<TeamObservation> {
        let mut cursors: Vec<_> = self
            .origins
            .iter()
            .map(|(&o, log)| {
                let from = needs.iter().map(|v| v.get(o)).min().unwrap_or(u64::MAX);
                (o, log.held.range(from.saturating_add(1)..).peekable())
            })
            .collect();
        let mut out = Vec::new();
        let mut spent = 0;
        let mut progress = true;
        while progress && out.len() < MAX_MESSAGE_OBSERVATIONS {
            progress = false;
            for (origin, cursor) in &mut cursors {
                let Some(&(&seq, held)) = cursor.peek() else {
                    continue;
                };
                let obs = TeamObservation {
                    origin: *origin,
                    seq,
                    landmarks: held.landmarks.clone(),
                    tick: held.tick,
                    tag: held.tag.clone(),
                };
                let cost = obs.wire_len();
                if spent + cost > budget || out.len() == MAX_MESSAGE_OBSERVATIONS {
                    return out;
                }
                spent += cost;
                cursor.next();
                out.push(obs);
                progress = true;
            }
        }
        out
    }

    /// The complex of these observations, inserted in `(origin, seq)` order.
    pub fn complex(&self) -> LandmarkComplex {
        let mut complex = LandmarkComplex::new();
        for obs in self.iter() {
            complex
                .insert_observation(&obs.landmarks)
                .expect("held observations were validated on insert");
        }
        complex
    }
}

#[cfg(test)]
mod tests;
