//! `insert_observation` and `apply_delta` on arbitrary operation
//! sequences: a source complex, and a replica fed deltas (the source's own,
//! slices of its log with overlap, and made-up ones). Crashes on a panic or
//! a broken invariant:
//! - a refused insertion or delta changes nothing (version, counts,
//!   observations, Betti numbers);
//! - every complex keeps version == log length, counts == its log per
//!   dimension, and every face of every stored simplex stored;
//! - the replica's log is a prefix of the source's, and equals it after a
//!   full sync.
//!
//! Made-up deltas that `apply_delta` does not check (a simplex before its
//! faces, a simplex twice, unsorted ids: findings F1-F3 of
//! docs/results/fuzz-2026-12-17.md) are skipped, so the fuzzer looks past
//! them; `LCX_FUZZ_UNCHECKED=1` applies them too (F1 then crashes at once).

#![no_main]

use std::collections::HashSet;
use std::sync::OnceLock;

use arbitrary::Arbitrary;
use lcx_proto::{Delta, LandmarkComplex, Simplex};
use libfuzzer_sys::fuzz_target;

#[derive(Arbitrary, Debug)]
enum Op {
    /// Any ids (mostly out of range or too many).
    Insert(Vec<u32>),
    /// Small ids, so observations overlap.
    InsertSmall(Vec<u8>),
    /// The replica applies everything after its version.
    Sync,
    /// A slice of the source's log starting at or before the replica's version.
    Slice(u16, u16),
    /// A made-up delta over small ids.
    Made {
        from: u8,
        to: u8,
        simplices: Vec<(u8, u8, u8, u8)>,
    },
    /// A made-up delta with any numbers.
    Wild {
        from: u64,
        to: u64,
        simplices: Vec<Vec<u32>>,
    },
}

fn unchecked() -> bool {
    static ON: OnceLock<bool> = OnceLock::new();
    *ON.get_or_init(|| std::env::var_os("LCX_FUZZ_UNCHECKED").is_some_and(|v| v == "1"))
}

type Seen = (u64, [u64; 3], u64, Option<lcx_proto::homology::Betti>);

fn seen(c: &LandmarkComplex) -> Seen {
    (c.version(), c.counts(), c.observations(), c.betti())
}

fn check(c: &LandmarkComplex) {
    assert_eq!(c.version(), c.simplices().len() as u64);
    let mut per_dim = [0u64; 3];
    for s in c.simplices() {
        per_dim[s.dim()] += 1;
    }
    assert_eq!(per_dim, c.counts());
    assert!(c.is_closed_under_faces());
    if let Some(b) = c.betti() {
        let [v, e, t] = per_dim.map(|n| n as i64);
        assert_eq!(b.euler_characteristic, v - e + t);
        assert_eq!(b.b0 as i64 - b.b1 as i64 + b.b2 as i64, v - e + t);
    }
}

/// Whether `d` stays inside what `apply_delta` assumes of a delta.
fn within_assumptions(replica: &LandmarkComplex, d: &Delta) -> bool {
    let skip = replica.version().saturating_sub(d.from) as usize;
    let mut have: HashSet<Simplex> = replica.simplices().iter().copied().collect();
    d.simplices.iter().skip(skip).all(|s| {
        let ids = s.ids();
        ids.windows(2).all(|w| w[0] < w[1])
            && s.facets().iter().all(|f| have.contains(f))
            && have.insert(*s)
    })
}

fn made_simplices(raw: &[(u8, u8, u8, u8)]) -> Vec<Simplex> {
    raw.iter()
        .filter_map(|&(n, a, b, c)| {
            let ids = [a as u32 % 16, b as u32 % 16, c as u32 % 16];
            Simplex::from_ids(&ids[..1 + n as usize % 3]).ok()
        })
        .collect()
}

fuzz_target!(|ops: Vec<Op>| {
    let mut source = LandmarkComplex::new();
    let mut replica = LandmarkComplex::new();
    for op in ops.iter().take(64) {
        match op {
            Op::Insert(ids) => {
                let before = seen(&source);
                if source.insert_observation(ids).is_err() {
                    assert_eq!(seen(&source), before);
                }
            }
            Op::InsertSmall(ids) => {
                let ids: Vec<u32> = ids.iter().map(|&i| u32::from(i % 32)).collect();
                let _ = source.insert_observation(&ids);
            }
            Op::Sync => {
                replica
                    .apply_delta(&source.delta_since(replica.version()))
                    .unwrap();
                assert_eq!(replica.simplices(), source.simplices());
            }
            Op::Slice(a, b) => {
                let from = u64::from(*a) % (replica.version() + 1);
                let to = from + u64::from(*b) % (source.version() - from + 1);
                let d = Delta {
                    from,
                    to,
                    simplices: source.simplices()[from as usize..to as usize].to_vec(),
                };
                let have = replica.version();
                replica.apply_delta(&d).unwrap();
                assert_eq!(replica.version(), have.max(to));
                assert_eq!(
                    replica.simplices(),
                    &source.simplices()[..replica.version() as usize]
                );
            }
            Op::Made {
                from,
                to,
                simplices,
            } => {
                let d = Delta {
                    from: u64::from(*from),
                    to: u64::from(*to),
                    simplices: made_simplices(simplices),
                };
                apply_made(&replica, &d);
            }
            Op::Wild {
                from,
                to,
                simplices,
            } => {
                let simplices = simplices
                    .iter()
                    .filter_map(|s| Simplex::from_ids(s).ok())
                    .collect();
                let d = Delta {
                    from: *from,
                    to: *to,
                    simplices,
                };
                apply_made(&replica, &d);
            }
        }
    }
    check(&source);
    check(&replica);
});

/// A made-up delta, applied to a copy of the replica (which then may no
/// longer be a prefix of the source): refused unchanged, or applied with
/// the invariants kept.
fn apply_made(replica: &LandmarkComplex, d: &Delta) {
    let mut replica = replica.clone();
    let replica = &mut replica;
    let consistent = d.to >= d.from && d.to - d.from == d.simplices.len() as u64;
    if consistent && d.from <= replica.version() && !within_assumptions(replica, d) && !unchecked()
    {
        return;
    }
    let before = seen(replica);
    match replica.apply_delta(d) {
        Err(_) => assert_eq!(seen(replica), before),
        Ok(_) => {
            assert_eq!(replica.version(), d.to.max(before.0));
            check(replica);
        }
    }
}
