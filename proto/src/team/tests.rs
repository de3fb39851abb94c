//! The observation set's unit and property tests: union semantics under any
//! delivery order, duplication and partition, and anti-entropy convergence.

use super::*;
use proptest::prelude::*;

fn obs(origin: u64, seq: u64, landmarks: &[LandmarkId]) -> TeamObservation {
    TeamObservation {
        origin,
        seq,
        landmarks: landmarks.to_vec(),
        tick: Some(seq * 3),
        tag: None,
    }
}

/// The complex as a sorted simplex list with its Betti numbers: what "equal
/// complexes" means whatever order the simplices arrived in.
fn shape(set: &ObservationSet) -> (Vec<crate::Simplex>, Option<crate::homology::Betti>) {
    let complex = set.complex();
    let mut simplices = complex.simplices().to_vec();
    simplices.sort_unstable();
    (simplices, complex.betti())
}

#[test]
fn version_vectors_count_only_gap_free_prefixes() {
    let mut set = ObservationSet::new();
    for seq in [1, 2, 4] {
        assert!(set.insert(obs(7, seq, &[1, 2])).unwrap());
    }
    set.insert(obs(9, 2, &[3])).unwrap();
    let vv = set.version_vector();
    assert_eq!(vv.get(7), 2);
    assert_eq!(vv.get(9), 0, "origin 9 has seq 2 but not 1");
    assert_eq!(serde_json::to_string(&vv).unwrap(), "[[7,2]]");
    set.insert(obs(7, 3, &[5])).unwrap();
    assert_eq!(set.version_vector().get(7), 4, "filling the gap joins 4");
    assert_eq!(set.missing_count(&VersionVector::default()), 5);
    assert_eq!(
        set.missing_count(&set.version_vector()),
        1,
        "9's seq 2 is past 9's prefix"
    );
}

#[test]
fn a_duplicate_is_a_no_op_and_a_conflict_keeps_the_first() {
    let mut set = ObservationSet::new();
    assert!(set.insert(obs(1, 1, &[3, 2, 2])).unwrap());
    assert!(
        !set.insert(obs(1, 1, &[2, 3])).unwrap(),
        "same landmarks in another order"
    );
    assert_eq!(
        set.insert(obs(1, 1, &[2, 4])),
        Err(TeamError::Conflict { origin: 1, seq: 1 })
    );
    assert_eq!(set.len(), 1);
    assert_eq!(set.iter().next().unwrap().landmarks, vec![2, 3]);
}

#[test]
fn bad_observations_are_refused_with_what_is_wrong() {
    let mut set = ObservationSet::new();
    assert!(matches!(
        set.insert(obs(1, 0, &[1])),
        Err(TeamError::OutOfRange { .. })
    ));
    assert!(matches!(
        set.insert(obs(MAX_AGENT_ID + 1, 1, &[1])),
        Err(TeamError::OutOfRange { .. })
    ));
    let many: Vec<LandmarkId> = (0..30).collect();
    let err = set.insert(obs(1, 1, &many)).unwrap_err();
    assert!(err.to_string().contains("(1, 1)"), "{err}");
    assert!(set.is_empty());
    let tagged = |tag: &str| TeamObservation {
        tag: Some(tag.into()),
        ..obs(2, 1, &[1])
    };
    assert!(matches!(
        set.insert(tagged("xyz")),
        Err(TeamError::BadTag { .. })
    ));
    assert!(matches!(
        set.insert(tagged(&"a".repeat(65))),
        Err(TeamError::BadTag { .. })
    ));
    let too_many = TeamMessage::Observations {
        items: (1..=MAX_MESSAGE_OBSERVATIONS as u64 + 1)
            .map(|s| obs(0, s, &[]))
            .collect(),
    };
    assert!(too_many.validate().is_err());
}

#[test]
fn messages_have_a_tagged_json_shape_and_wire_len_is_exact() {
    let o = obs(12, 345, &[0, 9, 10, 12345]);
    let m = TeamMessage::Observations {
        items: vec![o.clone()],
    };
    let json = serde_json::to_string(&m).unwrap();
    assert_eq!(
        json,
        r#"{"kind":"observations","items":[{"origin":12,"seq":345,"landmarks":[0,9,10,12345],"tick":1035}]}"#
    );
    assert_eq!(serde_json::from_str::<TeamMessage>(&json).unwrap(), m);
    for o in [
        o,
        obs(0, 1, &[]),
        TeamObservation {
            tick: None,
            ..obs(1, 99, &[7])
        },
        TeamObservation {
            tag: Some("0123456789abcdef".into()),
            ..obs(1, 99, &[7])
        },
    ] {
        assert_eq!(
            o.wire_len(),
            serde_json::to_string(&o).unwrap().len() + 1,
            "{o:?}"
        );
    }
    let d = TeamMessage::Digest {
        have: VersionVector::from(vec![[3, 9], [1, 2]]),
    };
    assert_eq!(
        serde_json::to_string(&d).unwrap(),
        r#"{"kind":"digest","have":[[1,2],[3,9]]}"#
    );
    assert!(serde_json::from_str::<TeamMessage>(r#"{"kind":"digest","have":[],"x":1}"#).is_err());
}

#[test]
fn selection_round_robins_origins_within_the_budget() {
    let mut set = ObservationSet::new();
    for seq in 1..=10 {
        set.insert(obs(0, seq, &[1])).unwrap();
        set.insert(obs(1, seq, &[2])).unwrap();
    }
    let theirs = VersionVector::from(vec![[0, 4]]);
    let one = obs(0, 5, &[1]).wire_len();
    let picked = set.select_missing(&[&theirs], 3 * one);
    let keys: Vec<_> = picked.iter().map(|o| (o.origin, o.seq)).collect();
    assert_eq!(keys, vec![(0, 5), (1, 1), (0, 6)]);
    assert!(
        set.select_missing(&[&set.version_vector()], 1 << 20)
            .is_empty()
    );
    assert!(set.select_missing(&[], 1 << 20).is_empty(), "nobody asked");
    assert!(
        set.select_missing(&[&theirs], one - 1).is_empty(),
        "nothing fits"
    );
}

/// Observations over `origins` robots, each with seqs 1..=n and small
/// landmark sets, so that different robots' observations share landmarks.
fn observations() -> impl Strategy<Value = Vec<TeamObservation>> {
    (1usize..5, 1u64..12).prop_flat_map(|(origins, per_origin)| {
        let n = origins * per_origin as usize;
        prop::collection::vec(prop::collection::vec(0u32..14, 0..5), n).prop_map(move |sets| {
            sets.into_iter()
                .enumerate()
                .map(|(i, landmarks)| {
                    let origin = (i % origins) as u64;
                    let seq = (i / origins) as u64 + 1;
                    TeamObservation {
                        origin,
                        seq,
                        landmarks,
                        tick: Some(i as u64),
                        tag: None,
                    }
                })
                .collect()
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// Any delivery order with any duplicates gives the same set, complex
    /// and Betti numbers as the observations in order.
    #[test]
    fn any_order_and_duplication_gives_equal_replicas(
        all in observations(),
        picks in prop::collection::vec(any::<prop::sample::Index>(), 0..60),
        seed in any::<u64>(),
    ) {
        let mut in_order = ObservationSet::new();
        for o in &all {
            in_order.insert(o.clone()).unwrap();
        }
        let mut shuffled: Vec<_> = all.clone();
        shuffled.extend(picks.iter().map(|i| all[i.index(all.len())].clone()));
        let mut state = seed | 1;
        for i in (1..shuffled.len()).rev() {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            shuffled.swap(i, (state % (i as u64 + 1)) as usize);
        }
        let mut other = ObservationSet::new();
        for o in shuffled {
            other.insert(o).unwrap();
        }
        prop_assert_eq!(&other, &in_order);
        prop_assert_eq!(other.version_vector(), in_order.version_vector());
        prop_assert_eq!(shape(&other), shape(&in_order));
    }

    /// Merge is idempotent, commutative and associative.
    #[test]
    fn merge_is_a_semilattice_join(all in observations(), cuts in prop::collection::vec(0u8..3, 64)) {
        let mut parts = [ObservationSet::new(), ObservationSet::new(), ObservationSet::new()];
        for (o, &c) in all.iter().zip(cuts.iter().cycle()) {
            parts[c as usize].insert(o.clone()).unwrap();
        }
        let join = |a: &ObservationSet, b: &ObservationSet| {
            let mut out = a.clone();
            out.merge(b).unwrap();
            out
        };
        let [a, b, c] = &parts;
        prop_assert_eq!(join(a, a), a.clone());
        prop_assert_eq!(join(a, b), join(b, a));
        prop_assert_eq!(join(&join(a, b), c), join(a, &join(b, c)));
        prop_assert_eq!(shape(&join(&join(a, b), c)), shape(&join(&join(c, a), b)));
    }

    /// Robots each start with their own observations and meet in any
    /// schedule of pairwise contacts while partitioned; once the partition
    /// heals and every pair has met, a bounded number of anti-entropy rounds
    /// (digest, then what the digest lacks within the budget) makes all
    /// replicas equal to the union, and each replica's complex equal to the
    /// union's.
    #[test]
    fn anti_entropy_after_a_partition_heals_converges(
        all in observations(),
        contacts in prop::collection::vec((0usize..4, 0usize..4, any::<bool>()), 0..40),
        budget_observations in 1usize..6,
    ) {
        let robots = 4;
        let mut replicas: Vec<ObservationSet> = vec![ObservationSet::new(); robots];
        let mut union = ObservationSet::new();
        for o in &all {
            replicas[o.origin as usize % robots].insert(o.clone()).unwrap();
            union.insert(o.clone()).unwrap();
        }
        let longest = all.iter().map(TeamObservation::wire_len).max().unwrap_or(1);
        let budget = budget_observations * longest;
        let exchange = |replicas: &mut Vec<ObservationSet>, from: usize, to: usize| {
            let digest = replicas[to].version_vector();
            let sent = replicas[from].select_missing(&[&digest], budget);
            prop_assert!(sent.iter().map(TeamObservation::wire_len).sum::<usize>() <= budget);
            for o in sent {
                replicas[to].insert(o).unwrap();
            }
            Ok(())
        };
        // The partition: only contacts inside {0, 1} or inside {2, 3}; a
        // contact marked false is lost on the radio.
        for &(a, b, delivered) in &contacts {
            if a != b && (a < 2) == (b < 2) && delivered {
                exchange(&mut replicas, a, b)?;
            }
        }
        // Healed: every ordered pair meets once per round.
        let rounds_bound = all.len().div_ceil(budget_observations) * robots + 1;
        let mut rounds = 0;
        while replicas.iter().any(|r| r != &union) {
            prop_assert!(rounds < rounds_bound, "not converged after {} rounds", rounds);
            for from in 0..robots {
                for to in 0..robots {
                    if from != to {
                        exchange(&mut replicas, from, to)?;
                    }
                }
            }
            rounds += 1;
        }
        for r in &replicas {
            prop_assert_eq!(shape(r), shape(&union));
        }
    }
}
