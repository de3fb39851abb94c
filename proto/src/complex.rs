//! The landmark complex: an abstract simplicial complex over landmark ids.
//!
//! An observation of landmarks `{a, b, c, ...}` adds the simplex and all of its
//! faces up to dimension [`LandmarkComplex::max_dim`] (2 by default: vertices,
//! edges, triangles). Every simplex that becomes new is appended to a change
//! log; the log's length is the complex's *version*. A replica that applies
//! the [`Delta`] after its own version reaches exactly the source's state,
//! which is how agents keep their local copy in step with the server.
//!
//! Cost of an insertion of `k` distinct landmarks is `O(k^3)` hash look-ups
//! (the number of faces up to dimension 2), never `O(2^k)`.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::homology::{Betti, Homology};
pub use crate::id_hash::{IdHasher, IdSet};

/// A landmark's integer id.
pub type LandmarkId = u32;

/// Largest landmark id accepted anywhere (ids fit in a signed 32-bit integer,
/// so other tools and SQLite see the same number).
pub const MAX_LANDMARK_ID: LandmarkId = i32::MAX as LandmarkId;

/// Most landmarks one observation may hold: twice the densest 15 m disk of
/// the default maps (11 landmarks, grid-union, measured by
/// `sim/tests/landmark_cap.rs`; 6.3 on average). It bounds what one
/// observation can add to 24 + C(24, 2) + C(24, 3) = 2,324 simplices
/// (64 landmarks would add 43,744). A robot that sees more reports the
/// nearest 24 ([`crate::sensor::Scan::visible_ids`]).
pub const MAX_OBSERVATION_LANDMARKS: usize = 24;

/// Highest simplex dimension the complex stores explicitly.
pub const MAX_DIM: usize = 2;

/// Errors from building or updating a complex.
#[derive(Debug, Clone, thiserror::Error, PartialEq, Eq)]
pub enum ComplexError {
    #[error("an observation holds at most {max} landmarks, this one holds {got}")]
    TooManyLandmarks { got: usize, max: usize },
    #[error("landmark id {0} is out of range (0..={MAX_LANDMARK_ID})")]
    IdOutOfRange(u64),
    #[error("the dimension cap must be 0, 1 or 2, got {0}")]
    BadDimension(usize),
    #[error(
        "delta starts at version {from} but this replica is at version {have}: changes are missing"
    )]
    Gap { from: u64, have: u64 },
    #[error(
        "delta is inconsistent: it claims versions {from}..{to} but carries {carried} simplices"
    )]
    BadDelta { from: u64, to: u64, carried: usize },
    #[error("a simplex must hold 1 to 3 distinct landmark ids, got {0:?}")]
    BadSimplex(Vec<u64>),
    #[error("delta simplex {0:?} does not list its ids in ascending order")]
    UnsortedSimplex(Simplex),
    #[error("delta brings {0:?}, which is already stored or earlier in the delta")]
    RepeatedSimplex(Simplex),
    #[error("delta brings {simplex:?} before its face {face:?}")]
    MissingFace { simplex: Simplex, face: Simplex },
    #[error(
        "delta disagrees with this replica's log at version {0}: it comes from another history"
    )]
    Diverged(u64),
}

/// A simplex of dimension 0, 1 or 2 with its vertex ids sorted ascending.
///
/// On the wire a simplex is its sorted id tuple: `[3]`, `[3, 7]`, `[3, 7, 9]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Simplex {
    Vertex(LandmarkId),
    Edge(LandmarkId, LandmarkId),
    Triangle(LandmarkId, LandmarkId, LandmarkId),
}

impl Simplex {
    /// Builds a simplex from 1 to 3 distinct ids in any order.
    pub fn from_ids(ids: &[LandmarkId]) -> Result<Self, ComplexError> {
        let mut v = ids.to_vec();
        v.sort_unstable();
        let bad = || ComplexError::BadSimplex(ids.iter().map(|&i| u64::from(i)).collect());
        if v.windows(2).any(|w| w[0] == w[1]) {
            return Err(bad());
        }
        if let Some(&id) = v.iter().find(|&&id| id > MAX_LANDMARK_ID) {
            return Err(ComplexError::IdOutOfRange(u64::from(id)));
        }
        match v.as_slice() {
            [a] => Ok(Simplex::Vertex(*a)),
            [a, b] => Ok(Simplex::Edge(*a, *b)),
            [a, b, c] => Ok(Simplex::Triangle(*a, *b, *c)),
            _ => Err(bad()),
        }
    }

    /// 0 for a vertex, 1 for an edge, 2 for a triangle.
    pub fn dim(&self) -> usize {
        match self {
            Simplex::Vertex(_) => 0,
            Simplex::Edge(..) => 1,
            Simplex::Triangle(..) => 2,
        }
    }

    /// The sorted vertex ids.
    pub fn ids(&self) -> Vec<LandmarkId> {
        match *self {
            Simplex::Vertex(a) => vec![a],
            Simplex::Edge(a, b) => vec![a, b],
            Simplex::Triangle(a, b, c) => vec![a, b, c],
        }
    }

    /// True when the ids are strictly ascending (how every simplex is
    /// stored; [`Simplex::from_ids`] makes them so).
    pub fn is_canonical(&self) -> bool {
        match *self {
            Simplex::Vertex(_) => true,
            Simplex::Edge(a, b) => a < b,
            Simplex::Triangle(a, b, c) => a < b && b < c,
        }
    }

    /// The proper faces of dimension one lower (empty for a vertex).
    pub fn facets(&self) -> Vec<Simplex> {
        match *self {
            Simplex::Vertex(_) => vec![],
            Simplex::Edge(a, b) => vec![Simplex::Vertex(a), Simplex::Vertex(b)],
            Simplex::Triangle(a, b, c) => {
                vec![
                    Simplex::Edge(a, b),
                    Simplex::Edge(a, c),
                    Simplex::Edge(b, c),
                ]
            }
        }
    }
}

impl Serialize for Simplex {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match *self {
            Simplex::Vertex(a) => [a].serialize(serializer),
            Simplex::Edge(a, b) => [a, b].serialize(serializer),
            Simplex::Triangle(a, b, c) => [a, b, c].serialize(serializer),
        }
    }
}

impl<'de> Deserialize<'de> for Simplex {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let ids = Vec::<LandmarkId>::deserialize(deserializer)?;
        Simplex::from_ids(&ids).map_err(serde::de::Error::custom)
    }
}

/// What one observation newly added, per dimension.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Added {
    /// `new[k]` = number of k-simplices this observation added.
    pub new: [u64; 3],
}

impl Added {
    /// True when the observation added nothing.
    pub fn is_empty(&self) -> bool {
        self.new == [0; 3]
    }
}

impl std::ops::AddAssign for Added {
    fn add_assign(&mut self, rhs: Self) {
        for k in 0..3 {
            self.new[k] += rhs.new[k];
        }
    }
}

/// The changes between two versions of a complex: the simplices appended to
/// the change log after version `from`, up to version `to`, in log order.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Delta {
    pub from: u64,
    pub to: u64,
    pub simplices: Vec<Simplex>,
}

/// The landmark complex with its change log and its curve.
#[derive(Clone, Debug)]
pub struct LandmarkComplex {
    /// Faces above this dimension are not stored (0, 1 or 2).
    max_dim: usize,
    /// Membership test for every stored simplex.
    members: IdSet<Simplex>,
    /// Every stored simplex in the order it became new; `log.len()` is the version.
    log: Vec<Simplex>,
    /// Number of stored simplices per dimension.
    counts: [u64; 3],
    /// `curve[i]` = counts after observation `i + 1` (the paper's x-axis).
    curve: Vec<[u64; 3]>,
    /// The Betti numbers, kept current with every added simplex; `None`
    /// when the owner does not need them (see [`LandmarkComplex::without_homology`]).
    homology: Option<Homology>,
    /// `betti_curve[i]` = Betti numbers after observation `i + 1`, parallel
    /// to `curve` (empty without homology).
    betti_curve: Vec<Betti>,
}

impl Default for LandmarkComplex {
    fn default() -> Self {
        Self::new()
    }
}

impl PartialEq for LandmarkComplex {
    /// Two complexes are equal when they hold the same simplices, whatever
    /// order they were inserted in.
    fn eq(&self, other: &Self) -> bool {
        self.members == other.members
    }
}

impl LandmarkComplex {
    /// An empty complex storing faces up to dimension 2.
    pub fn new() -> Self {
        Self::with_max_dim(MAX_DIM).expect("2 is a valid dimension")
    }

    /// An empty complex storing faces up to `max_dim` (0, 1 or 2).
    pub fn with_max_dim(max_dim: usize) -> Result<Self, ComplexError> {
        if max_dim > MAX_DIM {
            return Err(ComplexError::BadDimension(max_dim));
        }
        Ok(Self {
            max_dim,
            members: IdSet::default(),
            log: Vec::new(),
            counts: [0; 3],
            curve: Vec::new(),
            homology: Some(Homology::new()),
            betti_curve: Vec::new(),
        })
    }

    /// An empty complex (faces up to dimension 2) that does not keep its
    /// Betti numbers: for owners that never ask for them and insert at high
    /// rates (the training env's reward).
    pub fn without_homology() -> Self {
        Self {
            homology: None,
            ..Self::new()
        }
    }

    /// The Betti numbers now, or `None` for a complex built
    /// [`without_homology`](LandmarkComplex::without_homology).
    pub fn betti(&self) -> Option<Betti> {
        self.homology.as_ref().map(Homology::betti)
    }

    /// Betti numbers after each observation, parallel to [`LandmarkComplex::curve`]
    /// (empty without homology). A replica fed by deltas has none: the curve
    /// is not replicated.
    pub fn betti_curve(&self) -> &[Betti] {
        &self.betti_curve
    }

    /// Column additions the homology's reductions performed (a cost figure).
    pub fn homology_column_additions(&self) -> Option<u64> {
        self.homology.as_ref().map(Homology::column_additions)
    }

    /// The dimension cap.
    pub fn max_dim(&self) -> usize {
        self.max_dim
    }

    /// The version: the number of simplices ever added.
    pub fn version(&self) -> u64 {
        self.log.len() as u64
    }

    /// Stored simplices per dimension.
    pub fn counts(&self) -> [u64; 3] {
        self.counts
    }

    /// Observations inserted so far (including ones that added nothing).
    pub fn observations(&self) -> u64 {
        self.curve.len() as u64
    }

    /// Counts after each observation: `curve()[i]` is after observation `i + 1`.
    pub fn curve(&self) -> &[[u64; 3]] {
        &self.curve
    }

    /// True when the simplex is stored.
    pub fn contains(&self, simplex: &Simplex) -> bool {
        self.members.contains(simplex)
    }

    /// True when the landmark is a stored vertex.
    pub fn contains_vertex(&self, id: LandmarkId) -> bool {
        self.members.contains(&Simplex::Vertex(id))
    }

    /// Every stored simplex in log order.
    pub fn simplices(&self) -> &[Simplex] {
        &self.log
    }

    /// Stored simplices of one dimension, sorted.
    pub fn simplices_of_dim(&self, dim: usize) -> Vec<Simplex> {
        let mut out: Vec<Simplex> = self
            .log
            .iter()
            .copied()
            .filter(|s| s.dim() == dim)
            .collect();
        out.sort_unstable();
        out
    }

    /// Checks an observation without changing anything; returns its sorted,
    /// de-duplicated ids.
    pub fn validate_observation(landmarks: &[LandmarkId]) -> Result<Vec<LandmarkId>, ComplexError> {
        if let Some(&id) = landmarks.iter().find(|&&id| id > MAX_LANDMARK_ID) {
            return Err(ComplexError::IdOutOfRange(u64::from(id)));
        }
        let mut ids = landmarks.to_vec();
        ids.sort_unstable();
        ids.dedup();
        if ids.len() > MAX_OBSERVATION_LANDMARKS {
            return Err(ComplexError::TooManyLandmarks {
                got: ids.len(),
                max: MAX_OBSERVATION_LANDMARKS,
            });
        }
        Ok(ids)
    }

    /// Inserts one observation (a set of landmark ids; duplicates are ignored,
    /// an empty set is a valid observation that adds nothing) with all of its
    /// faces up to the dimension cap. Returns what became new.
    pub fn insert_observation(&mut self, landmarks: &[LandmarkId]) -> Result<Added, ComplexError> {
        let ids = Self::validate_observation(landmarks)?;
        let mut added = Added::default();
        let k = ids.len();
        for &id in &ids {
            self.add(Simplex::Vertex(id), &mut added);
        }
        if self.max_dim >= 1 {
            for i in 0..k {
                for j in i + 1..k {
                    self.add(Simplex::Edge(ids[i], ids[j]), &mut added);
                }
            }
        }
        if self.max_dim >= 2 {
            for i in 0..k {
                for j in i + 1..k {
                    for l in j + 1..k {
                        // The triangles over ids[0] come first: every later
                        // one's boundary is a sum of theirs (see
                        // Homology::add_coned_triangle).
                        let coned = i > 0;
                        self.insert(Simplex::Triangle(ids[i], ids[j], ids[l]), coned, &mut added);
                    }
                }
            }
        }
        self.curve.push(self.counts);
        if let Some(h) = &self.homology {
            self.betti_curve.push(h.betti());
        }
        Ok(added)
    }

    fn add(&mut self, simplex: Simplex, added: &mut Added) {
        self.insert(simplex, false, added);
    }

    /// Stores `simplex` if it is new. `coned`: a triangle whose three cone
    /// triangles over one vertex are stored already, so the homology counts
    /// it without a reduction.
    fn insert(&mut self, simplex: Simplex, coned: bool, added: &mut Added) {
        if self.members.insert(simplex) {
            if let Some(h) = &mut self.homology {
                match simplex {
                    Simplex::Vertex(a) => h.add_vertex(a),
                    Simplex::Edge(a, b) => h.add_edge(a, b),
                    Simplex::Triangle(a, b, c) if coned => h.add_coned_triangle(a, b, c),
                    Simplex::Triangle(a, b, c) => h.add_triangle(a, b, c),
                }
            }
            self.log.push(simplex);
            self.counts[simplex.dim()] += 1;
            added.new[simplex.dim()] += 1;
        }
    }

    /// The changes after version `since` (clamped to the current version).
    pub fn delta_since(&self, since: u64) -> Delta {
        let to = self.version();
        let from = since.min(to);
        Delta {
            from,
            to,
            simplices: self.log[from as usize..].to_vec(),
        }
    }

    /// At most `limit` of the changes after `since`: the first page of
    /// [`LandmarkComplex::delta_since`]. The page reaches version `to`; the
    /// rest follows from there.
    pub fn delta_page(&self, since: u64, limit: usize) -> Delta {
        let from = since.min(self.version());
        let to = (from as usize).saturating_add(limit).min(self.log.len());
        Delta {
            from,
            to: to as u64,
            simplices: self.log[from as usize..to].to_vec(),
        }
    }

    /// Applies a delta from the source to this replica. Overlap with what the
    /// replica already has is skipped; a delta that starts after the
    /// replica's version is refused (changes would be missing).
    ///
    /// A replica fed only through deltas has the same log as its source, so
    /// its version means the same thing. The curve is not replicated.
    pub fn apply_delta(&mut self, delta: &Delta) -> Result<Added, ComplexError> {
        let have = self.version();
        if delta.to < delta.from || (delta.to - delta.from) as usize != delta.simplices.len() {
            return Err(ComplexError::BadDelta {
                from: delta.from,
                to: delta.to,
                carried: delta.simplices.len(),
            });
        }
        if delta.from > have {
            return Err(ComplexError::Gap {
                from: delta.from,
                have,
            });
        }
        let skip = (have - delta.from) as usize;
        // What the replica has already must be what the delta says it is.
        let overlap = skip.min(delta.simplices.len());
        let from = delta.from as usize;
        if let Some(i) = (0..overlap).find(|&i| self.log[from + i] != delta.simplices[i]) {
            return Err(ComplexError::Diverged((from + i) as u64));
        }
        // The rest is checked whole before anything changes: canonical ids,
        // nothing repeated, every face before the simplex (a delta made by
        // `delta_since` always passes).
        let fresh = &delta.simplices[overlap..];
        let mut earlier: IdSet<Simplex> = IdSet::default();
        for simplex in fresh {
            if !simplex.is_canonical() {
                return Err(ComplexError::UnsortedSimplex(*simplex));
            }
            if self.contains(simplex) || !earlier.insert(*simplex) {
                return Err(ComplexError::RepeatedSimplex(*simplex));
            }
            if simplex.dim() <= self.max_dim
                && let Some(face) = simplex
                    .facets()
                    .into_iter()
                    .find(|f| !self.contains(f) && !earlier.contains(f))
            {
                return Err(ComplexError::MissingFace {
                    simplex: *simplex,
                    face,
                });
            }
        }
        let mut added = Added::default();
        for simplex in fresh {
            if simplex.dim() <= self.max_dim {
                self.add(*simplex, &mut added);
            }
        }
        Ok(added)
    }

    /// True when every stored simplex has all of its faces stored.
    pub fn is_closed_under_faces(&self) -> bool {
        self.log
            .iter()
            .all(|s| s.facets().iter().all(|f| self.members.contains(f)))
    }
}

#[cfg(test)]
mod tests;
