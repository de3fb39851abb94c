//! Property-driven fuzzing of the landmark complex's public entry points
//! (docs/reliability.md, F1-F3): `validate_observation`, `insert_observation`, `apply_delta`
//! and the `Delta` JSON decoder, against an independent model.
//!
//! Each test draws `LCX_FUZZ_CASES` inputs (default [`DEFAULT_CASES`]; every
//! input is a sequence of operations; 0 or a value that is not a number is
//! refused, so no setting makes a test pass without trying anything), from a
//! random seed unless `LCX_FUZZ_SEED` (a decimal u64) is set, and prints the
//! seed and how many inputs and operations it tried, so a run reads as a fuzz
//! report and a failure names the seed that replays it:
//!
//! ```sh
//! LCX_FUZZ_CASES=20000 cargo test --release -p lcx-proto --test fuzz_complex -- --nocapture
//! ```
//!
//! What a user would notice, asserted after every operation:
//! - nothing panics;
//! - a refused input leaves the complex exactly as it was (version, counts,
//!   observations, curve, log, Betti numbers);
//! - an accepted input keeps the invariants: version == log length, counts
//!   == per-dimension counts of `simplices()`, every face of every stored
//!   simplex stored and logged before it, the model's simplex set, the
//!   Euler characteristic of the counts, b0 equal to the pieces a
//!   union-find over the stored edges counts (all three Betti numbers equal
//!   to a dense-rank computation on small complexes), and a replica fed the
//!   deltas equals its source.
//!
//! Deltas that are well typed but malformed (a simplex before its faces, a
//! simplex twice, unsorted ids: F1-F3 of `docs/results/fuzz-2026-12-17.md`)
//! are refused with the error [`verdict`] predicts from the documented
//! rules, by every delta test: the `finding_*` tests pin one example each.

use std::collections::BTreeSet;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicU64, Ordering};

use lcx_proto::complex::{ComplexError, IdSet, MAX_LANDMARK_ID, MAX_OBSERVATION_LANDMARKS};
use lcx_proto::homology::betti_by_rank;
use lcx_proto::{Delta, LandmarkComplex, LandmarkId, Simplex};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

/// Inputs per test when `LCX_FUZZ_CASES` is not set: the whole file takes a
/// few seconds in a debug build.
const DEFAULT_CASES: u32 = 256;

/// Largest complex (in simplices) whose Betti numbers are also computed by
/// dense elimination (cubic).
const RANK_CHECK_MAX: usize = 90;

/// `LCX_FUZZ_CASES`, or [`DEFAULT_CASES`] when it is not set; panics on 0
/// or on a value that is not a number.
fn cases() -> u32 {
    match std::env::var("LCX_FUZZ_CASES") {
        Err(_) => DEFAULT_CASES,
        Ok(v) => match v.trim().parse() {
            Ok(n) if n > 0 => n,
            _ => panic!("LCX_FUZZ_CASES={v:?}: give a number of inputs of 1 or more"),
        },
    }
}

/// `LCX_FUZZ_SEED`, or a fresh seed when it is not set; panics on a value
/// that is not a decimal u64.
fn seed(name: &str) -> u64 {
    match std::env::var("LCX_FUZZ_SEED") {
        Err(_) => {
            use std::hash::{BuildHasher, RandomState};
            RandomState::new().hash_one(name)
        }
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("LCX_FUZZ_SEED={v:?} is not a decimal u64")),
    }
}

/// A runner with the case count from the environment, `seed` (printed), and
/// no regression files.
fn runner(name: &str, seed: u64) -> TestRunner {
    let mut bytes = [0u8; 32];
    bytes[..8].copy_from_slice(&seed.to_le_bytes());
    println!("{name}: {} inputs, LCX_FUZZ_SEED={seed}", cases());
    let config = Config {
        cases: cases(),
        failure_persistence: None,
        ..Config::default()
    };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &bytes))
}

/// Counts what a test tried (shrinking included) and prints it at the end.
#[derive(Default)]
struct Tally {
    inputs: AtomicU64,
    ops: AtomicU64,
    accepted: AtomicU64,
    refused: AtomicU64,
    /// The largest complex (simplices) any input built.
    largest: AtomicU64,
}

impl Tally {
    fn input(&self, ops: usize) {
        self.inputs.fetch_add(1, Ordering::Relaxed);
        self.ops.fetch_add(ops as u64, Ordering::Relaxed);
    }

    fn outcome<T, E>(&self, r: &Result<T, E>) {
        let counter = if r.is_ok() {
            &self.accepted
        } else {
            &self.refused
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }

    fn complex(&self, c: &LandmarkComplex) {
        self.largest.fetch_max(c.version(), Ordering::Relaxed);
    }

    fn report(&self, name: &str) {
        let n = |c: &AtomicU64| c.load(Ordering::Relaxed);
        println!(
            "{name}: tried {} inputs ({} operations): {} accepted, {} refused; largest complex {} simplices",
            n(&self.inputs),
            n(&self.ops),
            n(&self.accepted),
            n(&self.refused),
            n(&self.largest),
        );
    }
}

/// Runs `strategy` through `test`; panics with proptest's minimal failing
/// input, after printing the tally either way.
fn fuzz<S: Strategy>(
    name: &str,
    tally: &Tally,
    strategy: S,
    test: impl Fn(S::Value) -> Result<(), TestCaseError>,
) where
    S::Value: std::fmt::Debug,
{
    let seed = seed(name);
    let mut runner = runner(name, seed);
    let result = runner.run(&strategy, |input| {
        // A panic is a finding like any failed assertion: turn it into one
        // so proptest shrinks it.
        match catch_unwind(AssertUnwindSafe(|| test(input))) {
            Ok(r) => r,
            Err(panic) => {
                let what = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                Err(TestCaseError::fail(format!("panicked: {what}")))
            }
        }
    });
    tally.report(name);
    if let Err(e) = result {
        panic!("{name} (replay with LCX_FUZZ_SEED={}): {e}", seed);
    }
}

// ---------------------------------------------------------------- strategies

/// Mostly small ids (so observations overlap), some at and past the top of
/// the range, some anywhere.
fn landmark_id() -> impl Strategy<Value = LandmarkId> {
    prop_oneof![
        12 => 0u32..24,
        1 => (MAX_LANDMARK_ID - 2)..=(MAX_LANDMARK_ID + 2),
        1 => any::<u32>(),
        1 => Just(u32::MAX),
    ]
}

/// Raw observations: small ones (duplicates likely), empty ones, and ones
/// with a few landmarks fewer to a few more than the cap, repeated ids
/// mixed in (only distinct ids count towards the cap).
fn observation() -> impl Strategy<Value = Vec<LandmarkId>> {
    const CAP: usize = MAX_OBSERVATION_LANDMARKS;
    let near_cap = (
        prop::collection::btree_set(100u32..100 + 3 * CAP as u32, CAP - 3..=CAP + 3),
        0usize..6,
        any::<bool>(),
    )
        .prop_map(|(distinct, repeats, reversed)| {
            let mut raw: Vec<LandmarkId> = distinct.into_iter().collect();
            let again: Vec<LandmarkId> = raw.iter().copied().take(repeats).collect();
            raw.extend(again);
            if reversed {
                raw.reverse();
            }
            raw
        });
    prop_oneof![
        30 => prop::collection::vec(landmark_id(), 0..8),
        2 => Just(vec![]),
        2 => near_cap,
    ]
}

#[derive(Clone, Debug)]
enum InsertOp {
    Insert(Vec<LandmarkId>),
    Validate(Vec<LandmarkId>),
}

fn insert_op() -> impl Strategy<Value = InsertOp> {
    prop_oneof![
        4 => observation().prop_map(InsertOp::Insert),
        1 => observation().prop_map(InsertOp::Validate),
    ]
}

// ---------------------------------------------------------------- the model

/// Sorted, de-duplicated ids of an acceptable observation, or why not,
/// written from the documented rules (not from the implementation).
fn model_validate(raw: &[LandmarkId]) -> Result<Vec<LandmarkId>, &'static str> {
    if raw.iter().any(|&id| id > MAX_LANDMARK_ID) {
        return Err("out of range");
    }
    let ids: Vec<LandmarkId> = raw
        .iter()
        .copied()
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    if ids.len() > MAX_OBSERVATION_LANDMARKS {
        return Err("too many");
    }
    Ok(ids)
}

/// The model's simplex: its sorted ids, [`NONE`] where it has fewer than 3.
type Face = [LandmarkId; 3];
const NONE: LandmarkId = u32::MAX;

fn face_of(s: &Simplex) -> Face {
    let ids = s.ids();
    [0, 1, 2].map(|i| ids.get(i).copied().unwrap_or(NONE))
}

fn face_dim(f: &Face) -> usize {
    f.iter().filter(|&&id| id != NONE).count() - 1
}

/// Every face (1 to `max_dim + 1` ids) of the observation `ids` (sorted).
fn model_faces(ids: &[LandmarkId], max_dim: usize) -> Vec<Face> {
    let mut out: Vec<Face> = ids.iter().map(|&a| [a, NONE, NONE]).collect();
    let k = ids.len();
    for i in 0..k {
        for j in i + 1..k {
            if max_dim >= 1 {
                out.push([ids[i], ids[j], NONE]);
            }
            if max_dim >= 2 {
                for l in j + 1..k {
                    out.push([ids[i], ids[j], ids[l]]);
                }
            }
        }
    }
    out
}

/// Logs longer than this are compared by their last [`LOG_TAIL`] entries
/// only (copying a long log at every operation would be most of the run).
const LOG_COPY_MAX: usize = 4096;
const LOG_TAIL: usize = 256;

/// What a user can observe of a complex, to tell "unchanged" exactly.
#[derive(Debug, PartialEq)]
struct Observable {
    version: u64,
    counts: [u64; 3],
    observations: u64,
    curve: Option<[u64; 3]>,
    curve_len: usize,
    /// The whole log, or its tail when it is long.
    log: Vec<Simplex>,
    betti: Option<lcx_proto::homology::Betti>,
}

fn observable(c: &LandmarkComplex) -> Observable {
    let log = c.simplices();
    let kept = if log.len() > LOG_COPY_MAX {
        &log[log.len() - LOG_TAIL..]
    } else {
        log
    };
    Observable {
        version: c.version(),
        counts: c.counts(),
        observations: c.observations(),
        curve: c.curve().last().copied(),
        curve_len: c.curve().len(),
        log: kept.to_vec(),
        betti: c.betti(),
    }
}

/// Whether `s` is a well-formed simplex: 1 to 3 strictly ascending ids in range.
fn well_formed(s: &Simplex) -> bool {
    let ids = s.ids();
    ids.windows(2).all(|w| w[0] < w[1]) && ids.iter().all(|&id| id <= MAX_LANDMARK_ID)
}

/// Connected pieces of the vertices and edges in `log`, by a union-find of
/// its own (independent of the homology's).
fn pieces(log: &[Simplex]) -> u64 {
    let mut parent: std::collections::HashMap<LandmarkId, LandmarkId> = Default::default();
    fn root(
        parent: &mut std::collections::HashMap<LandmarkId, LandmarkId>,
        x: LandmarkId,
    ) -> LandmarkId {
        let mut r = x;
        while parent[&r] != r {
            r = parent[&r];
        }
        parent.insert(x, r);
        r
    }
    let mut pieces = 0u64;
    for s in log {
        match *s {
            Simplex::Vertex(a) => {
                parent.insert(a, a);
                pieces += 1;
            }
            Simplex::Edge(a, b) => {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                if ra != rb {
                    parent.insert(ra, rb);
                    pieces -= 1;
                }
            }
            Simplex::Triangle(..) => {}
        }
    }
    pieces
}

/// The invariants every complex keeps, whatever it was fed.
fn check_invariants(c: &LandmarkComplex) -> Result<(), TestCaseError> {
    let log = c.simplices();
    prop_assert_eq!(c.version(), log.len() as u64, "version != log length");
    let mut per_dim = [0u64; 3];
    let mut seen: IdSet<Simplex> = IdSet::default();
    for s in log {
        prop_assert!(well_formed(s), "malformed simplex {:?} stored", s);
        prop_assert!(s.dim() <= c.max_dim(), "{:?} above the dimension cap", s);
        // A filtration: every face is logged before the simplices on it.
        for f in s.facets() {
            prop_assert!(seen.contains(&f), "{:?} logged before its face {:?}", s, f);
        }
        prop_assert!(seen.insert(*s), "{:?} logged twice", s);
        prop_assert!(c.contains(s));
        per_dim[s.dim()] += 1;
    }
    prop_assert_eq!(c.counts(), per_dim, "counts != simplices() per dimension");
    prop_assert!(c.is_closed_under_faces());
    if log.len() <= LOG_COPY_MAX {
        for (dim, &n) in per_dim.iter().enumerate() {
            let of_dim = c.simplices_of_dim(dim);
            prop_assert_eq!(of_dim.len() as u64, n);
            prop_assert!(
                of_dim.windows(2).all(|w| w[0] < w[1]),
                "simplices_of_dim unsorted"
            );
        }
    }
    if let Some(b) = c.betti() {
        let [v, e, t] = per_dim.map(|n| n as i64);
        prop_assert_eq!(b.euler_characteristic, v - e + t, "Euler characteristic");
        prop_assert_eq!(b.b0, pieces(log), "b0 != the pieces of the stored edges");
        if log.len() <= RANK_CHECK_MAX {
            let ids: Vec<Vec<LandmarkId>> = log.iter().map(Simplex::ids).collect();
            prop_assert_eq!(b, betti_by_rank(&ids), "incremental homology != dense rank");
        }
        if let Some(last) = c.betti_curve().last() {
            prop_assert_eq!(*last, b, "the Betti curve's last entry is not current");
        }
    }
    if let Some(last) = c.curve().last() {
        prop_assert_eq!(*last, c.counts(), "the curve's last entry is not current");
    }
    Ok(())
}

// ---------------------------------------------------------------- insert

/// One complex of each kind fed the same operations: the model's set, the
/// documented validation, refusals that change nothing.
fn run_inserts(ops: &[InsertOp], tally: &Tally) -> Result<(), TestCaseError> {
    let mut complexes = [
        LandmarkComplex::new(),
        LandmarkComplex::without_homology(),
        LandmarkComplex::with_max_dim(1).unwrap(),
        LandmarkComplex::with_max_dim(0).unwrap(),
    ];
    let mut models: [IdSet<Face>; 4] = Default::default();
    for op in ops {
        match op {
            InsertOp::Validate(raw) => {
                let got = LandmarkComplex::validate_observation(raw);
                tally.outcome(&got);
                check_validation(raw, got.as_ref().map(|ids| Some(&ids[..])))?;
            }
            InsertOp::Insert(raw) => {
                for (c, model) in complexes.iter_mut().zip(&mut models) {
                    let before = observable(c);
                    let got = c.insert_observation(raw);
                    tally.outcome(&got);
                    check_validation(raw, got.as_ref().map(|_| None))?;
                    match got {
                        Err(_) => prop_assert_eq!(observable(c), before, "a refusal changed it"),
                        Ok(added) => {
                            let ids = model_validate(raw).unwrap();
                            let mut new = [0u64; 3];
                            for f in model_faces(&ids, c.max_dim()) {
                                let dim = face_dim(&f);
                                if model.insert(f) {
                                    new[dim] += 1;
                                }
                            }
                            prop_assert_eq!(added.new, new, "Added != the model's new faces");
                            let grew: u64 = new.iter().sum();
                            prop_assert_eq!(c.version(), before.version + grew);
                            prop_assert_eq!(c.observations(), before.observations + 1);
                            // the log only grew: what it held is still its start
                            let kept = before.version as usize - before.log.len();
                            prop_assert_eq!(
                                &c.simplices()[kept..before.version as usize],
                                &before.log[..]
                            );
                        }
                    }
                }
            }
        }
    }
    for (c, model) in complexes.iter().zip(&models) {
        tally.complex(c);
        check_invariants(c)?;
        let stored: IdSet<Face> = c.simplices().iter().map(face_of).collect();
        prop_assert_eq!(&stored, model, "stored simplices != the model's");
    }
    // The complexes of one dimension cap agree whatever they keep.
    prop_assert_eq!(&complexes[0], &complexes[1]);
    prop_assert_eq!(complexes[0].simplices(), complexes[1].simplices());
    Ok(())
}

/// A verdict on `raw` against the documented rules: `Ok(Some(ids))` from
/// `validate_observation`, `Ok(None)` from an insertion (no ids returned).
fn check_validation(
    raw: &[LandmarkId],
    got: Result<Option<&[LandmarkId]>, &ComplexError>,
) -> Result<(), TestCaseError> {
    match (model_validate(raw), got) {
        (Ok(want), Ok(ids)) => {
            if let Some(ids) = ids {
                prop_assert_eq!(ids, &want[..]);
            }
        }
        (Err("out of range"), Err(ComplexError::IdOutOfRange(id))) => {
            prop_assert!(*id > u64::from(MAX_LANDMARK_ID) && raw.contains(&(*id as u32)));
        }
        (Err("too many"), Err(ComplexError::TooManyLandmarks { got, max })) => {
            prop_assert_eq!(*max, MAX_OBSERVATION_LANDMARKS);
            prop_assert_eq!(*got, model_validate_len(raw));
        }
        (want, got) => prop_assert!(false, "{:?}: wanted {:?}, got {:?}", raw, want, got),
    }
    Ok(())
}

fn model_validate_len(raw: &[LandmarkId]) -> usize {
    raw.iter().collect::<BTreeSet<_>>().len()
}

#[test]
fn insert_observation_and_validate_never_panic_and_keep_the_invariants() {
    let tally = Tally::default();
    fuzz(
        "insert_observation",
        &tally,
        prop::collection::vec(insert_op(), 0..24),
        |ops| {
            tally.input(ops.len());
            run_inserts(&ops, &tally)
        },
    );
}

#[test]
fn only_dimension_caps_0_to_2_are_accepted() {
    for dim in 0..64 {
        let c = LandmarkComplex::with_max_dim(dim);
        assert_eq!(c.is_ok(), dim <= 2, "{dim}");
    }
    let c = LandmarkComplex::with_max_dim(usize::MAX);
    assert_eq!(c.unwrap_err(), ComplexError::BadDimension(usize::MAX));
}

// ---------------------------------------------------------------- deltas

/// How a delta sent to the replica is made.
#[derive(Clone, Debug)]
enum DeltaOp {
    /// The source takes an observation (always valid ids).
    Insert(Vec<LandmarkId>),
    /// The replica applies everything after its version.
    Sync,
    /// The replica applies a slice of the source's log that starts at or
    /// before its version (overlap) and ends anywhere after that start.
    Slice(prop::sample::Index, prop::sample::Index),
    /// A malformed delta that must be refused.
    Bad(BadDelta),
}

/// Malformed deltas `apply_delta` documents refusing.
#[derive(Clone, Debug)]
enum BadDelta {
    /// `to < from`.
    Backwards { from: u64, back: u64, len: usize },
    /// A slice whose `to - from` is not its length: one simplex more or fewer,
    /// or `to` moved by `shift`.
    WrongLength { extra: bool, shift: i64 },
    /// Starts after the replica's version (changes missing).
    Gap { ahead: u64, len: usize },
    /// Numbers at the top of the range.
    Huge { from: u64, to: u64, len: usize },
}

fn bad_delta() -> impl Strategy<Value = BadDelta> {
    prop_oneof![
        (any::<u64>(), 1u64..5, 0usize..4).prop_map(|(from, back, len)| BadDelta::Backwards {
            from: from.max(back),
            back,
            len
        }),
        (any::<bool>(), -3i64..4).prop_map(|(extra, shift)| BadDelta::WrongLength { extra, shift }),
        (1u64..1000, 0usize..4).prop_map(|(ahead, len)| BadDelta::Gap { ahead, len }),
        (
            prop_oneof![
                Just(u64::MAX),
                Just(u64::MAX - 1),
                Just(i64::MAX as u64),
                Just(0)
            ],
            prop_oneof![
                Just(u64::MAX),
                Just(u64::MAX - 1),
                Just(i64::MAX as u64 + 1)
            ],
            0usize..3
        )
            .prop_map(|(from, to, len)| BadDelta::Huge { from, to, len }),
    ]
}

fn small_observation() -> impl Strategy<Value = Vec<LandmarkId>> {
    prop::collection::vec(0u32..20, 0..6)
}

fn delta_op() -> impl Strategy<Value = DeltaOp> {
    prop_oneof![
        5 => small_observation().prop_map(DeltaOp::Insert),
        2 => Just(DeltaOp::Sync),
        2 => (any::<prop::sample::Index>(), any::<prop::sample::Index>())
            .prop_map(|(a, b)| DeltaOp::Slice(a, b)),
        3 => bad_delta().prop_map(DeltaOp::Bad),
    ]
}

/// Some well-formed simplices (padding for malformed deltas).
fn filler(source: &LandmarkComplex, len: usize) -> Vec<Simplex> {
    (0..len)
        .map(|i| {
            source
                .simplices()
                .get(i)
                .copied()
                .unwrap_or(Simplex::Vertex(i as u32))
        })
        .collect()
}

/// The malformed delta `bad` for a replica at version `have`.
fn make_bad(bad: &BadDelta, source: &LandmarkComplex, have: u64) -> Delta {
    match *bad {
        BadDelta::Backwards { from, back, len } => Delta {
            from,
            to: from - back,
            simplices: filler(source, len),
        },
        BadDelta::WrongLength { extra, shift } => {
            let mut d = source.delta_since(have);
            if shift != 0 {
                d.to = d.to.saturating_add_signed(shift);
                if d.to == d.from + d.simplices.len() as u64 {
                    d.to += 1;
                }
            } else if extra || d.simplices.is_empty() {
                d.simplices.push(filler(source, 1)[0]);
            } else {
                d.simplices.pop();
            }
            d
        }
        BadDelta::Gap { ahead, len } => {
            let from = have + ahead;
            let simplices = if from + len as u64 <= source.version() {
                source.simplices()[from as usize..from as usize + len].to_vec()
            } else {
                filler(source, len)
            };
            Delta {
                from,
                to: from + len as u64,
                simplices,
            }
        }
        BadDelta::Huge { from, to, len } => Delta {
            from,
            to,
            simplices: filler(source, len),
        },
    }
}

/// What `apply_delta` must answer `d` on `replica`, from its documented
/// rules: `Some(error)` for a refusal, `None` for acceptance. In order: the
/// length (`to - from` against the simplices carried), a gap after the
/// replica's version, the overlap against the replica's log, then each
/// simplex after the overlap in turn: ids in ascending order, not stored
/// and not earlier in the delta, and (up to the replica's dimension cap)
/// every face stored or earlier in the delta.
fn verdict(replica: &LandmarkComplex, d: &Delta) -> Option<ComplexError> {
    let log = replica.simplices();
    let have = log.len() as u64;
    if d.to < d.from || d.to - d.from != d.simplices.len() as u64 {
        return Some(ComplexError::BadDelta {
            from: d.from,
            to: d.to,
            carried: d.simplices.len(),
        });
    }
    if d.from > have {
        return Some(ComplexError::Gap { from: d.from, have });
    }
    let from = d.from as usize;
    let overlap = (log.len() - from).min(d.simplices.len());
    if let Some(i) = (0..overlap).find(|&i| log[from + i] != d.simplices[i]) {
        return Some(ComplexError::Diverged((from + i) as u64));
    }
    let mut known: IdSet<Simplex> = log.iter().copied().collect();
    for s in &d.simplices[overlap..] {
        if !well_ordered(s) {
            return Some(ComplexError::UnsortedSimplex(*s));
        }
        if known.contains(s) {
            return Some(ComplexError::RepeatedSimplex(*s));
        }
        if s.dim() <= replica.max_dim()
            && let Some(face) = s.facets().into_iter().find(|f| !known.contains(f))
        {
            return Some(ComplexError::MissingFace { simplex: *s, face });
        }
        known.insert(*s);
    }
    None
}

/// Whether the ids of `s` ascend strictly.
fn well_ordered(s: &Simplex) -> bool {
    s.ids().windows(2).all(|w| w[0] < w[1])
}

fn run_deltas(ops: &[DeltaOp], tally: &Tally) -> Result<(), TestCaseError> {
    let mut source = LandmarkComplex::new();
    let mut replicas = [LandmarkComplex::new(), LandmarkComplex::without_homology()];
    for op in ops {
        if let DeltaOp::Insert(obs) = op {
            source.insert_observation(obs).unwrap();
            continue;
        }
        for replica in &mut replicas {
            let have = replica.version();
            let before = observable(replica);
            match op {
                DeltaOp::Insert(_) => unreachable!(),
                DeltaOp::Sync | DeltaOp::Slice(..) => {
                    let d = if let DeltaOp::Slice(a, b) = op {
                        let from = a.index(have as usize + 1) as u64;
                        let to = from + b.index((source.version() - from) as usize + 1) as u64;
                        Delta {
                            from,
                            to,
                            simplices: source.simplices()[from as usize..to as usize].to_vec(),
                        }
                    } else {
                        source.delta_since(have)
                    };
                    let got = replica.apply_delta(&d);
                    tally.outcome(&got);
                    let added = got.map_err(|e| {
                        TestCaseError::fail(format!("a well-formed delta {d:?} refused: {e}"))
                    })?;
                    let to = d.to.max(have);
                    prop_assert_eq!(replica.version(), to);
                    prop_assert_eq!(added.new.iter().sum::<u64>(), to - have);
                    prop_assert_eq!(replica.simplices(), &source.simplices()[..to as usize]);
                }
                DeltaOp::Bad(bad) => {
                    let d = make_bad(bad, &source, have);
                    let want = verdict(replica, &d)
                        .ok_or_else(|| TestCaseError::fail(format!("{d:?} is not malformed")))?;
                    let got = replica.apply_delta(&d);
                    tally.outcome(&got);
                    prop_assert_eq!(got, Err(want), "{:?}", d);
                    prop_assert_eq!(observable(replica), before, "a refused delta changed it");
                }
            }
        }
    }
    tally.complex(&source);
    for replica in &mut replicas {
        check_invariants(replica)?;
        let d = source.delta_since(replica.version());
        replica.apply_delta(&d).unwrap();
        prop_assert_eq!(
            &*replica,
            &source,
            "a replica fed every delta != its source"
        );
        prop_assert_eq!(replica.simplices(), source.simplices());
        prop_assert_eq!(replica.counts(), source.counts());
        check_invariants(replica)?;
        // Everything again, and overlapping: nothing changes.
        let again = replica.apply_delta(&source.delta_since(0)).unwrap();
        prop_assert!(again.is_empty());
    }
    prop_assert_eq!(
        replicas[0].betti(),
        source.betti(),
        "replica's Betti numbers"
    );
    check_invariants(&source)
}

#[test]
fn apply_delta_refuses_malformed_deltas_unchanged_and_replicas_reach_the_source() {
    let tally = Tally::default();
    fuzz(
        "apply_delta",
        &tally,
        prop::collection::vec(delta_op(), 0..32),
        |ops| {
            tally.input(ops.len());
            run_deltas(&ops, &tally)
        },
    );
}

// ---------------------------------------------------------------- JSON deltas

/// A JSON value that is sometimes a number of the right kind.
fn json_number() -> impl Strategy<Value = String> {
    prop_oneof![
        8 => (0u64..40).prop_map(|n| n.to_string()),
        1 => any::<u64>().prop_map(|n| n.to_string()),
        1 => any::<i64>().prop_map(|n| n.to_string()),
        1 => prop::sample::select(vec![
            "-1", "-0", "0.5", "1e3", "1e999", "18446744073709551616", "2147483647",
            "2147483648", "4294967295", "4294967296", "null", "true", "\"3\"", "[]", "{}",
        ])
        .prop_map(str::to_owned),
    ]
}

fn json_simplex() -> impl Strategy<Value = String> {
    prop::collection::vec(json_number(), 0..5).prop_map(|ns| format!("[{}]", ns.join(",")))
}

/// `Delta`-shaped JSON text with wrong types, huge numbers, unknown,
/// missing and repeated fields, and deep nesting.
fn json_delta_garbage() -> impl Strategy<Value = String> {
    let field = prop_oneof![
        4 => json_number().prop_map(|n| format!("\"from\":{n}")),
        4 => json_number().prop_map(|n| format!("\"to\":{n}")),
        4 => prop::collection::vec(json_simplex(), 0..6)
            .prop_map(|s| format!("\"simplices\":[{}]", s.join(","))),
        1 => json_number().prop_map(|n| format!("\"extra\":{n}")),
        1 => (1usize..300).prop_map(|d| format!("\"simplices\":{}{}", "[".repeat(d), "]".repeat(d))),
    ];
    prop::collection::vec(field, 0..5).prop_map(|fields| format!("{{{}}}", fields.join(",")))
}

/// Mostly decodable deltas: small ids in any order (repeats possible),
/// `to` usually consistent with the length, fields in any order.
fn json_delta_plausible() -> impl Strategy<Value = String> {
    (
        0u64..12,
        prop::collection::vec(prop::collection::vec(0u32..10, 1..=3), 0..6),
        prop_oneof![6 => Just(0i64), 1 => -2i64..3],
        any::<bool>(),
    )
        .prop_map(|(from, simplices, skew, reversed)| {
            let to = (from + simplices.len() as u64).saturating_add_signed(skew);
            let simplices: Vec<String> = simplices.iter().map(|s| format!("{s:?}")).collect();
            let mut fields = [
                format!("\"from\":{from}"),
                format!("\"to\":{to}"),
                format!("\"simplices\":[{}]", simplices.join(",")),
            ];
            if reversed {
                fields.reverse();
            }
            format!("{{{}}}", fields.join(","))
        })
}

fn json_delta() -> impl Strategy<Value = String> {
    prop_oneof![3 => json_delta_plausible(), 2 => json_delta_garbage()]
}

#[test]
fn delta_json_decoder_never_panics_and_decoded_deltas_apply_cleanly() {
    let tally = Tally::default();
    let mut base = LandmarkComplex::new();
    for obs in [&[1u32, 2, 3][..], &[3, 4], &[7], &[2, 5, 6, 8]] {
        base.insert_observation(obs).unwrap();
    }
    fuzz(
        "delta_json",
        &tally,
        (json_delta(), 0..=base.version()),
        |(text, cut)| {
            tally.input(1);
            // a replica at `cut`, fed the source's own log so far
            let mut replica = LandmarkComplex::new();
            replica
                .apply_delta(&base.delta_since(0).prefix(cut))
                .unwrap();
            let Ok(d) = serde_json::from_str::<Delta>(&text) else {
                tally.refused.fetch_add(1, Ordering::Relaxed);
                return Ok(());
            };
            for s in &d.simplices {
                prop_assert!(well_formed(s), "decoded a malformed simplex {:?}", s);
            }
            // What decoded writes back as the same delta.
            let back: Delta = serde_json::from_str(&serde_json::to_string(&d).unwrap()).unwrap();
            prop_assert_eq!(&back, &d);
            let before = observable(&replica);
            let want = verdict(&replica, &d);
            let got = replica.apply_delta(&d);
            tally.outcome(&got);
            match got {
                Err(e) => {
                    prop_assert_eq!(Some(e), want, "{:?}", d);
                    prop_assert_eq!(observable(&replica), before);
                }
                Ok(_) => {
                    prop_assert_eq!(want, None, "{:?} accepted", d);
                    tally.complex(&replica);
                    prop_assert_eq!(replica.version(), d.to.max(before.version));
                    check_invariants(&replica)?;
                }
            }
            Ok(())
        },
    );
}

/// The first `n` simplices of a delta that starts at 0.
trait Prefix {
    fn prefix(self, n: u64) -> Delta;
}

impl Prefix for Delta {
    fn prefix(mut self, n: u64) -> Delta {
        self.simplices.truncate(n as usize);
        self.to = self.from + self.simplices.len() as u64;
        self
    }
}

// ------------------------------------------------- well typed, malformed

/// Well-typed deltas that break the rules `apply_delta` checks after the
/// overlap: a simplex before its faces, a simplex twice, a simplex the
/// replica has already, and (Rust callers only; JSON cannot make them)
/// unsorted or repeated ids.
#[derive(Clone, Debug)]
enum Unchecked {
    MissingFace(Vec<LandmarkId>),
    Repeat(prop::sample::Index),
    Unsorted(LandmarkId, LandmarkId),
}

fn unchecked() -> impl Strategy<Value = Unchecked> {
    prop_oneof![
        prop::collection::vec(0u32..30, 2..4).prop_map(Unchecked::MissingFace),
        any::<prop::sample::Index>().prop_map(Unchecked::Repeat),
        (0u32..30, 0u32..30).prop_map(|(a, b)| Unchecked::Unsorted(a.max(b), a.min(b))),
    ]
}

#[test]
fn apply_delta_refuses_well_typed_but_malformed_deltas() {
    let tally = Tally::default();
    fuzz(
        "apply_delta_unchecked",
        &tally,
        (
            prop::collection::vec(small_observation(), 0..6),
            unchecked(),
        ),
        |(obs, bad)| {
            tally.input(1);
            let mut source = LandmarkComplex::new();
            for o in &obs {
                source.insert_observation(o).unwrap();
            }
            let mut replica = LandmarkComplex::new();
            replica.apply_delta(&source.delta_since(0)).unwrap();
            let have = replica.version();
            let simplices = match &bad {
                Unchecked::MissingFace(ids) => {
                    let s =
                        Simplex::from_ids(ids).map_err(|e| TestCaseError::reject(e.to_string()))?;
                    if s.facets().iter().all(|f| replica.contains(f)) || replica.contains(&s) {
                        return Err(TestCaseError::reject("faces present"));
                    }
                    vec![s]
                }
                Unchecked::Repeat(i) if have > 0 => {
                    vec![replica.simplices()[i.index(have as usize)]]
                }
                Unchecked::Repeat(_) => vec![Simplex::Vertex(1), Simplex::Vertex(1)],
                Unchecked::Unsorted(a, b) => {
                    vec![
                        Simplex::Vertex(*a),
                        Simplex::Vertex(*b),
                        Simplex::Edge(*a, *b),
                    ]
                }
            };
            let d = Delta {
                from: have,
                to: have + simplices.len() as u64,
                simplices,
            };
            let want = verdict(&replica, &d).ok_or_else(|| {
                TestCaseError::fail(format!("{bad:?} made {d:?}, which is well formed"))
            })?;
            let kind_fits = match (&bad, &want) {
                (Unchecked::MissingFace(_), ComplexError::MissingFace { simplex, .. }) => {
                    *simplex == d.simplices[0]
                }
                (Unchecked::Repeat(_), ComplexError::RepeatedSimplex(_)) => true,
                (
                    Unchecked::Unsorted(..),
                    ComplexError::UnsortedSimplex(_) | ComplexError::RepeatedSimplex(_),
                ) => true,
                _ => false,
            };
            prop_assert!(kind_fits, "{:?} predicted {:?}", bad, want);
            let before = observable(&replica);
            let got = replica.apply_delta(&d);
            tally.outcome(&got);
            prop_assert_eq!(got, Err(want), "{:?}", d);
            prop_assert_eq!(observable(&replica), before, "a refused delta changed it");
            Ok(())
        },
    );
}

#[test]
fn finding_f1_an_edge_before_its_vertices_is_refused_not_a_panic() {
    let mut replica = LandmarkComplex::new();
    let d: Delta = serde_json::from_str(r#"{"from":0,"to":1,"simplices":[[1,2]]}"#).unwrap();
    assert_eq!(
        replica.apply_delta(&d),
        Err(ComplexError::MissingFace {
            simplex: Simplex::Edge(1, 2),
            face: Simplex::Vertex(1)
        })
    );
    assert_eq!(replica.version(), 0);
}

#[test]
fn finding_f2_a_repeated_simplex_is_refused() {
    let mut replica = LandmarkComplex::new();
    let d: Delta = serde_json::from_str(r#"{"from":0,"to":2,"simplices":[[1],[1]]}"#).unwrap();
    assert_eq!(
        replica.apply_delta(&d),
        Err(ComplexError::RepeatedSimplex(Simplex::Vertex(1)))
    );
    assert_eq!((replica.version(), replica.counts()), (0, [0; 3]));
    // one already stored is refused the same way
    let one: Delta = serde_json::from_str(r#"{"from":0,"to":1,"simplices":[[1]]}"#).unwrap();
    replica.apply_delta(&one).unwrap();
    let again: Delta = serde_json::from_str(r#"{"from":1,"to":2,"simplices":[[1]]}"#).unwrap();
    assert_eq!(
        replica.apply_delta(&again),
        Err(ComplexError::RepeatedSimplex(Simplex::Vertex(1)))
    );
    assert_eq!((replica.version(), replica.counts()), (1, [1, 0, 0]));
}

#[test]
fn finding_f1_a_triangle_before_its_edges_is_refused_not_a_panic() {
    let mut replica = LandmarkComplex::new();
    let d: Delta =
        serde_json::from_str(r#"{"from":0,"to":4,"simplices":[[1],[2],[3],[1,2,3]]}"#).unwrap();
    assert_eq!(
        replica.apply_delta(&d),
        Err(ComplexError::MissingFace {
            simplex: Simplex::Triangle(1, 2, 3),
            face: Simplex::Edge(1, 2)
        })
    );
    assert_eq!(replica.version(), 0);
}

#[test]
fn finding_f3_an_unsorted_simplex_is_refused() {
    let mut replica = LandmarkComplex::new();
    let d = Delta {
        from: 0,
        to: 3,
        simplices: vec![Simplex::Vertex(3), Simplex::Vertex(5), Simplex::Edge(5, 3)],
    };
    assert_eq!(
        replica.apply_delta(&d),
        Err(ComplexError::UnsortedSimplex(Simplex::Edge(5, 3)))
    );
    assert_eq!(replica.version(), 0);
    assert!(!replica.contains(&Simplex::Edge(3, 5)));
}
