//! Betti numbers of the landmark complex over Z/2, kept current as simplices
//! arrive.
//!
//! The complex only grows, and its change log lists every face before the
//! simplices that contain it, so the log is a filtration and the standard
//! persistence column reduction can run one simplex at a time:
//!
//! - **b0** (connected pieces): a union-find over the vertices; each edge
//!   that joins two pieces lowers b0 by one.
//! - **a spanning forest**: an edge that joins two pieces is a tree edge,
//!   for good (nothing is ever removed); every other edge closes a cycle. A
//!   1-cycle is fixed by its non-tree edges alone, so a triangle's boundary
//!   can be written as the set of its non-tree edges (one to three of them):
//!   the rank of these columns is the rank of ∂2, and they are short.
//! - **rank of the boundary map ∂2**: each triangle's column (its non-tree
//!   edges, indexed by arrival order) is reduced against the columns kept
//!   so far, always cancelling its highest edge with the one kept column
//!   whose highest edge it is. A column that reduces to zero was already a
//!   sum of earlier boundaries (the triangle closes a 2-cycle of the stored
//!   2-skeleton); one that does not is kept, and fills one 1-cycle.
//!
//! Then `b1 = E - V + b0 - rank ∂2` and `b2 = T - rank ∂2`. b0 and b1 depend
//! only on the 2-skeleton, which is exactly what the complex stores, so they
//! are the landmark complex's own; b2 is the stored 2-skeleton's (a
//! 4-landmark observation stores a hollow tetrahedron, b2 = 1, where the full
//! complex would hold a solid one) and is reported for the Euler identity
//! `V - E + T = b0 - b1 + b2` only.
//!
//! Cost: an edge is two union-find look-ups; a triangle is one reduction,
//! usually zero to a few additions of short columns (measured in
//! `benches/homology.rs`).

use std::collections::HashMap;
use std::hash::BuildHasherDefault;

use serde::{Deserialize, Serialize};

use crate::id_hash::IdHasher;

/// A landmark's id (the same integer as [`crate::complex::LandmarkId`]).
type LandmarkId = u32;

/// The Betti numbers and Euler characteristic of a complex at one moment.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Betti {
    /// Connected pieces.
    pub b0: u64,
    /// Independent 1-cycles not filled by triangles: the map's holes.
    pub b1: u64,
    /// Independent 2-cycles of the stored 2-skeleton (see the module docs:
    /// not a property of the world).
    pub b2: u64,
    /// `V - E + T`, equal to `b0 - b1 + b2`.
    pub euler_characteristic: i64,
}

type IdMap<K, V> = HashMap<K, V, BuildHasherDefault<IdHasher>>;

/// No kept column has this edge as its highest.
const UNCLAIMED: u32 = u32::MAX;

/// The edge joined two pieces: it belongs to the spanning forest.
const TREE: u32 = u32::MAX;

/// Incremental Z/2 homology of a growing 2-dimensional simplicial complex.
///
/// Feed it every simplex once, faces first (a complex's change log is in that
/// order). Feeding a simplex twice, or before one of its faces, is a caller
/// bug and panics.
#[derive(Clone, Debug, Default)]
pub struct Homology {
    /// Vertex id -> its slot in the union-find arrays.
    vertex_slot: IdMap<LandmarkId, u32>,
    /// Union-find parent of each vertex slot (a root is its own parent).
    parent: Vec<u32>,
    /// Union-by-size: pieces' sizes, valid at roots.
    size: Vec<u32>,
    /// Edge -> its row in the boundary columns ([`TREE`] for a tree edge,
    /// which no column lists); non-tree edges are numbered in arrival order.
    edge_index: IdMap<(LandmarkId, LandmarkId), u32>,
    /// For each non-tree edge, the kept column whose highest edge it is, or UNCLAIMED.
    claimed_by: Vec<u32>,
    /// The reduced boundary columns kept so far, each sorted ascending, one
    /// after the other (kept columns never change, so one buffer holds all).
    column_rows: Vec<u32>,
    /// Where each kept column starts in `column_rows` (and, one past the
    /// last, where the next would).
    column_starts: Vec<u32>,
    /// Stored triangles.
    triangles: u64,
    /// Connected pieces.
    components: u64,
    /// Scratch space for a reduction, kept to avoid an allocation per triangle.
    work: Vec<u32>,
    scratch: Vec<u32>,
    /// Column additions performed so far (a cost figure for benchmarks).
    additions: u64,
}

impl Homology {
    /// An empty complex: every Betti number 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// The Betti numbers of everything added so far.
    pub fn betti(&self) -> Betti {
        let v = self.parent.len() as u64;
        let e = self.edge_index.len() as u64;
        let t = self.triangles;
        let rank2 = self.kept_columns() as u64;
        // rank ∂1 = V - b0, so dim ker ∂1 = E - V + b0; every kept column fills one cycle.
        let cycles = e + self.components - v;
        Betti {
            b0: self.components,
            b1: cycles - rank2,
            b2: t - rank2,
            euler_characteristic: v as i64 - e as i64 + t as i64,
        }
    }

    /// Column additions performed by all reductions so far.
    pub fn column_additions(&self) -> u64 {
        self.additions
    }

    /// Adds a vertex.
    pub fn add_vertex(&mut self, v: LandmarkId) {
        let slot = self.parent.len() as u32;
        let previous = self.vertex_slot.insert(v, slot);
        assert!(previous.is_none(), "vertex {v} added twice");
        self.parent.push(slot);
        self.size.push(1);
        self.components += 1;
    }

    /// Adds the edge `a < b`, whose vertices were added before.
    pub fn add_edge(&mut self, a: LandmarkId, b: LandmarkId) {
        let (ra, rb) = (self.root(self.slot(a)), self.root(self.slot(b)));
        let index = if ra == rb {
            self.claimed_by.push(UNCLAIMED);
            (self.claimed_by.len() - 1) as u32
        } else {
            TREE
        };
        let previous = self.edge_index.insert((a, b), index);
        assert!(previous.is_none(), "edge ({a}, {b}) added twice");
        if ra != rb {
            let (big, small) = if self.size[ra as usize] >= self.size[rb as usize] {
                (ra, rb)
            } else {
                (rb, ra)
            };
            self.parent[small as usize] = big;
            self.size[big as usize] += self.size[small as usize];
            self.components -= 1;
        }
    }

    /// Adds the triangle `a < b < c`, whose edges were added before.
    pub fn add_triangle(&mut self, a: LandmarkId, b: LandmarkId, c: LandmarkId) {
        self.triangles += 1;
        let mut column = std::mem::take(&mut self.work);
        column.clear();
        column.extend(
            [self.edge(a, b), self.edge(a, c), self.edge(b, c)]
                .into_iter()
                .filter(|&row| row != TREE),
        );
        column.sort_unstable();
        while let Some(&highest) = column.last() {
            let owner = self.claimed_by[highest as usize];
            if owner == UNCLAIMED {
                self.claimed_by[highest as usize] = self.kept_columns() as u32;
                if self.column_starts.is_empty() {
                    self.column_starts.push(0);
                }
                self.column_rows.extend_from_slice(&column);
                self.column_starts.push(self.column_rows.len() as u32);
                break;
            }
            self.additions += 1;
            let (start, end) = (
                self.column_starts[owner as usize] as usize,
                self.column_starts[owner as usize + 1] as usize,
            );
            symmetric_difference(&column, &self.column_rows[start..end], &mut self.scratch);
            std::mem::swap(&mut column, &mut self.scratch);
        }
        self.work = column;
    }

    /// Adds the triangle `a < b < c` whose boundary is known to be a sum of
    /// boundaries already added: its three cone triangles over one vertex
    /// `d` (`abd`, `acd`, `bcd`) are in the complex. It fills nothing, so no
    /// reduction is needed. An observation's triangles not holding its
    /// smallest landmark are all such (the smallest is `d`); they are most of
    /// a large view's triangles.
    pub fn add_coned_triangle(&mut self, a: LandmarkId, b: LandmarkId, c: LandmarkId) {
        debug_assert!(
            self.edge_index.contains_key(&(a, b))
                && self.edge_index.contains_key(&(a, c))
                && self.edge_index.contains_key(&(b, c)),
            "triangle ({a}, {b}, {c}) added before its edges"
        );
        self.triangles += 1;
    }

    fn kept_columns(&self) -> usize {
        self.column_starts.len().saturating_sub(1)
    }

    fn slot(&self, v: LandmarkId) -> u32 {
        *self
            .vertex_slot
            .get(&v)
            .unwrap_or_else(|| panic!("edge added before its vertex {v}"))
    }

    fn edge(&self, a: LandmarkId, b: LandmarkId) -> u32 {
        *self
            .edge_index
            .get(&(a, b))
            .unwrap_or_else(|| panic!("triangle added before its edge ({a}, {b})"))
    }

    /// The root of `slot`'s piece, halving the path on the way.
    fn root(&mut self, mut slot: u32) -> u32 {
        while self.parent[slot as usize] != slot {
            let grand = self.parent[self.parent[slot as usize] as usize];
            self.parent[slot as usize] = grand;
            slot = grand;
        }
        slot
    }
}

/// `out` = the Z/2 sum of two ascending index lists (their symmetric difference).
fn symmetric_difference(x: &[u32], y: &[u32], out: &mut Vec<u32>) {
    out.clear();
    let (mut i, mut j) = (0, 0);
    while i < x.len() && j < y.len() {
        match x[i].cmp(&y[j]) {
            std::cmp::Ordering::Less => {
                out.push(x[i]);
                i += 1;
            }
            std::cmp::Ordering::Greater => {
                out.push(y[j]);
                j += 1;
            }
            std::cmp::Ordering::Equal => {
                i += 1;
                j += 1;
            }
        }
    }
    out.extend_from_slice(&x[i..]);
    out.extend_from_slice(&y[j..]);
}

/// The Betti numbers of a closed set of simplices (each its sorted ids, 1
/// to 3 of them) by dense Gaussian elimination of both boundary matrices:
/// slow (cubic), independent of [`Homology`], for tests and cross-checks on
/// small complexes.
pub fn betti_by_rank(simplices: &[Vec<LandmarkId>]) -> Betti {
    let mut by_dim: [Vec<&[LandmarkId]>; 3] = Default::default();
    for s in simplices {
        by_dim[s.len() - 1].push(s);
    }
    let index = |dim: usize| -> HashMap<&[LandmarkId], usize> {
        by_dim[dim]
            .iter()
            .enumerate()
            .map(|(i, s)| (*s, i))
            .collect()
    };
    let (vertices, edges) = (index(0), index(1));
    let d1: Vec<Vec<usize>> = by_dim[1].iter().map(|e| faces_in(e, &vertices)).collect();
    let d2: Vec<Vec<usize>> = by_dim[2].iter().map(|t| faces_in(t, &edges)).collect();
    let rank1 = rank_z2(&d1, by_dim[0].len());
    let rank2 = rank_z2(&d2, by_dim[1].len());
    let (v, e, t) = (by_dim[0].len(), by_dim[1].len(), by_dim[2].len());
    Betti {
        b0: (v - rank1) as u64,
        b1: (e - rank1 - rank2) as u64,
        b2: (t - rank2) as u64,
        euler_characteristic: v as i64 - e as i64 + t as i64,
    }
}

/// The row of each facet (the simplex less one vertex) in `index`.
fn faces_in(s: &[LandmarkId], index: &HashMap<&[LandmarkId], usize>) -> Vec<usize> {
    (0..s.len())
        .map(|drop| {
            let facet: Vec<LandmarkId> = s
                .iter()
                .enumerate()
                .filter(|&(i, _)| i != drop)
                .map(|(_, &id)| id)
                .collect();
            *index
                .get(facet.as_slice())
                .expect("the set is closed under faces")
        })
        .collect()
}

/// Rank over Z/2 of the matrix whose columns list their nonzero rows.
fn rank_z2(columns: &[Vec<usize>], rows: usize) -> usize {
    let words = rows.div_ceil(64).max(1);
    let mut matrix: Vec<Vec<u64>> = columns
        .iter()
        .map(|col| {
            let mut bits = vec![0u64; words];
            for &r in col {
                bits[r / 64] ^= 1 << (r % 64);
            }
            bits
        })
        .collect();
    let mut rank = 0;
    for row in 0..rows {
        let (w, bit) = (row / 64, 1u64 << (row % 64));
        let Some(p) = (rank..matrix.len()).find(|&c| matrix[c][w] & bit != 0) else {
            continue;
        };
        matrix.swap(rank, p);
        let pivot = matrix[rank].clone();
        for (c, col) in matrix.iter_mut().enumerate() {
            if c != rank && col[w] & bit != 0 {
                for (x, y) in col.iter_mut().zip(&pivot) {
                    *x ^= y;
                }
            }
        }
        rank += 1;
    }
    rank
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::complex::LandmarkComplex;
    use proptest::prelude::*;
    use proptest::test_runner::RngSeed;

    /// The configuration of this crate's property tests: the seed from
    /// `LCX_FUZZ_SEED` (a decimal u64) or a fresh one, printed (a failing
    /// test shows it), so that `LCX_FUZZ_SEED=N cargo test` replays the run.
    pub(crate) fn proptest_config() -> ProptestConfig {
        let seed = match std::env::var("LCX_FUZZ_SEED") {
            Ok(v) => v
                .trim()
                .parse()
                .unwrap_or_else(|_| panic!("LCX_FUZZ_SEED={v:?} is not a decimal u64")),
            Err(_) => rand_seed(),
        };
        println!("proptest: LCX_FUZZ_SEED={seed}");
        ProptestConfig {
            rng_seed: RngSeed::Fixed(seed),
            ..ProptestConfig::default()
        }
    }

    fn rand_seed() -> u64 {
        use std::hash::{BuildHasher, RandomState};
        RandomState::new().hash_one(std::time::SystemTime::now())
    }

    fn ids(c: &LandmarkComplex) -> Vec<Vec<u32>> {
        c.simplices().iter().map(|s| s.ids()).collect()
    }

    fn betti_of(observations: &[&[u32]]) -> Betti {
        let mut c = LandmarkComplex::new();
        for o in observations {
            c.insert_observation(o).unwrap();
        }
        c.betti().expect("tracked by default")
    }

    fn betti(b0: u64, b1: u64, b2: u64, euler_characteristic: i64) -> Betti {
        Betti {
            b0,
            b1,
            b2,
            euler_characteristic,
        }
    }

    #[test]
    fn an_empty_complex_has_no_pieces() {
        assert_eq!(Homology::new().betti(), Betti::default());
    }

    #[test]
    fn three_edges_make_a_hole_and_the_triangle_fills_it() {
        assert_eq!(betti_of(&[&[1, 2], &[2, 3], &[1, 3]]), betti(1, 1, 0, 0));
        assert_eq!(
            betti_of(&[&[1, 2], &[2, 3], &[1, 3], &[1, 2, 3]]),
            betti(1, 0, 0, 1)
        );
    }

    #[test]
    fn separate_observations_are_separate_pieces() {
        assert_eq!(betti_of(&[&[1, 2, 3], &[7, 8], &[9]]), betti(3, 0, 0, 3));
        // One shared landmark joins them.
        assert_eq!(betti_of(&[&[1, 2, 3], &[3, 8], &[8, 9]]), betti(1, 0, 0, 1));
    }

    #[test]
    fn a_ring_of_overlapping_views_around_an_obstacle_is_one_hole() {
        // Eight landmarks around a square obstacle, each view sees three
        // neighbours on the ring: triangles all the way round, a hole inside.
        let ring: Vec<[u32; 3]> = (0..8).map(|i| [i, (i + 1) % 8, (i + 2) % 8]).collect();
        let views: Vec<&[u32]> = ring.iter().map(|v| v.as_slice()).collect();
        let b = betti_of(&views);
        assert_eq!((b.b0, b.b1), (1, 1));
        // A view across the middle fills it.
        let mut filled = views.clone();
        filled.push(&[0, 2, 4, 6]);
        let b = betti_of(&filled);
        assert_eq!((b.b0, b.b1), (1, 0));
    }

    #[test]
    fn a_four_landmark_view_stores_a_hollow_tetrahedron() {
        // The 2-skeleton of a 3-simplex: b2 = 1 (see the module docs).
        assert_eq!(betti_of(&[&[1, 2, 3, 4]]), betti(1, 0, 1, 2));
    }

    #[test]
    fn euler_identity_and_counts_agree_on_a_sample() {
        // By hand: the 2-skeleton of the 4-simplex on 1..=5 (5 vertices, 10
        // edges, 10 triangles: four hollow 2-spheres' worth, b2 = 4), the
        // triangles 5-6-7 and 7-8-1 hanging off it (their edges 1-5, 5-7,
        // 7-1 close a loop no triangle fills: b1 = 1), and the edge 10-11
        // apart (b0 = 2). Counts: 10 vertices, 17 edges, 12 triangles.
        let mut c = LandmarkComplex::new();
        for o in [&[1, 2, 3, 4, 5][..], &[5, 6, 7], &[7, 8, 1], &[10, 11]] {
            c.insert_observation(o).unwrap();
        }
        assert_eq!(c.counts(), [10, 17, 12]);
        let b = c.betti().expect("tracked by default");
        let [v, e, t] = c.counts().map(|n| n as i64);
        assert_eq!(b.euler_characteristic, v - e + t);
        assert_eq!(b, betti(2, 1, 4, 5));
        assert_eq!(b, betti_by_rank(&ids(&c)));
    }

    fn observations() -> impl Strategy<Value = Vec<Vec<u32>>> {
        // Few ids and small views: holes, shared faces and 2-cycles are common.
        prop::collection::vec(prop::collection::vec(0u32..14, 0..5), 0..40)
    }

    proptest! {
        #![proptest_config(proptest_config())]

        #[test]
        fn incremental_betti_equals_brute_force_rank(obs in observations()) {
            let mut c = LandmarkComplex::new();
            for o in &obs {
                c.insert_observation(o).unwrap();
                // After every observation, not only at the end.
                prop_assert_eq!(c.betti().unwrap(), betti_by_rank(&ids(&c)));
            }
        }

        #[test]
        fn a_replica_fed_by_deltas_has_the_sources_betti(obs in observations(), cut in any::<prop::sample::Index>()) {
            let mut source = LandmarkComplex::new();
            let mut replica = LandmarkComplex::new();
            let cut = cut.index(obs.len() + 1);
            for (i, o) in obs.iter().enumerate() {
                if i == cut {
                    replica.apply_delta(&source.delta_since(replica.version())).unwrap();
                }
                source.insert_observation(o).unwrap();
            }
            replica.apply_delta(&source.delta_since(replica.version())).unwrap();
            prop_assert_eq!(replica.betti(), source.betti());
        }

        #[test]
        fn one_skeleton_betti_ignores_triangles(obs in observations()) {
            let mut c = LandmarkComplex::with_max_dim(1).unwrap();
            for o in &obs { c.insert_observation(o).unwrap(); }
            prop_assert_eq!(c.betti().unwrap(), betti_by_rank(&ids(&c)));
        }
    }
}
