//! The complex's unit and property tests.

use super::*;
use proptest::prelude::*;

#[test]
fn a_triangle_observation_adds_all_faces() {
    let mut c = LandmarkComplex::new();
    let added = c.insert_observation(&[9, 3, 7]).unwrap();
    assert_eq!(added.new, [3, 3, 1]);
    assert_eq!(c.counts(), [3, 3, 1]);
    assert!(c.contains(&Simplex::Triangle(3, 7, 9)));
    assert!(c.contains(&Simplex::Edge(3, 9)));
    assert_eq!(c.version(), 7);
    assert_eq!(c.observations(), 1);
}

#[test]
fn faces_of_large_observations_stop_at_dimension_two() {
    let mut c = LandmarkComplex::new();
    let ids: Vec<u32> = (0..10).collect();
    let added = c.insert_observation(&ids).unwrap();
    assert_eq!(added.new, [10, 45, 120]);
}

#[test]
fn dimension_cap_is_a_parameter() {
    let mut c = LandmarkComplex::with_max_dim(1).unwrap();
    assert_eq!(c.insert_observation(&[1, 2, 3]).unwrap().new, [3, 3, 0]);
    assert_eq!(
        LandmarkComplex::with_max_dim(3).unwrap_err(),
        ComplexError::BadDimension(3)
    );
}

#[test]
fn duplicates_inside_an_observation_are_ignored_and_empty_counts() {
    let mut c = LandmarkComplex::new();
    assert_eq!(c.insert_observation(&[4, 4, 4]).unwrap().new, [1, 0, 0]);
    assert!(c.insert_observation(&[]).unwrap().is_empty());
    assert_eq!(c.observations(), 2);
    assert_eq!(c.curve(), &[[1, 0, 0], [1, 0, 0]]);
}

#[test]
fn bad_observations_are_refused_and_change_nothing() {
    let mut c = LandmarkComplex::new();
    let too_many: Vec<u32> = (0..25).collect();
    assert_eq!(
        c.insert_observation(&too_many).unwrap_err(),
        ComplexError::TooManyLandmarks { got: 25, max: 24 }
    );
    assert_eq!(
        c.insert_observation(&[1, u32::MAX]).unwrap_err(),
        ComplexError::IdOutOfRange(u64::from(u32::MAX))
    );
    assert_eq!(c.version(), 0);
    assert_eq!(c.observations(), 0);
}

#[test]
fn simplices_serialize_as_sorted_tuples() {
    let s = Simplex::from_ids(&[5, 1]).unwrap();
    assert_eq!(serde_json::to_string(&s).unwrap(), "[1,5]");
    let back: Simplex = serde_json::from_str("[9,2,4]").unwrap();
    assert_eq!(back, Simplex::Triangle(2, 4, 9));
    assert!(serde_json::from_str::<Simplex>("[1,1]").is_err());
    assert!(serde_json::from_str::<Simplex>("[]").is_err());
    assert!(serde_json::from_str::<Simplex>("[1,2,3,4]").is_err());
}

#[test]
fn a_delta_with_a_gap_is_refused() {
    let mut source = LandmarkComplex::new();
    source.insert_observation(&[1, 2]).unwrap();
    source.insert_observation(&[3, 4]).unwrap();
    let mut replica = LandmarkComplex::new();
    let late = source.delta_since(3);
    assert_eq!(
        replica.apply_delta(&late).unwrap_err(),
        ComplexError::Gap { from: 3, have: 0 }
    );
    let mut forged = source.delta_since(0);
    forged.simplices.pop();
    assert!(matches!(
        replica.apply_delta(&forged),
        Err(ComplexError::BadDelta { .. })
    ));
    replica.apply_delta(&source.delta_since(0)).unwrap();
    assert_eq!(replica, source);
    // Overlapping deltas are harmless.
    replica.apply_delta(&source.delta_since(1)).unwrap();
    assert_eq!(replica.version(), source.version());
}

fn observations() -> impl Strategy<Value = Vec<Vec<u32>>> {
    prop::collection::vec(prop::collection::vec(0u32..40, 0..8), 0..30)
}

proptest! {
    #![proptest_config(crate::homology::tests::proptest_config())]

    #[test]
    fn final_complex_is_independent_of_insertion_order(obs in observations(), seed in any::<u64>()) {
        let mut a = LandmarkComplex::new();
        for o in &obs { a.insert_observation(o).unwrap(); }
        let mut shuffled = obs.clone();
        // Deterministic shuffle from the seed.
        let mut state = seed | 1;
        for i in (1..shuffled.len()).rev() {
            state ^= state << 13; state ^= state >> 7; state ^= state << 17;
            shuffled.swap(i, (state % (i as u64 + 1)) as usize);
        }
        let mut b = LandmarkComplex::new();
        for o in &shuffled { b.insert_observation(o).unwrap(); }
        prop_assert_eq!(&a, &b);
        prop_assert_eq!(a.counts(), b.counts());
        prop_assert_eq!(a.version(), b.version());
    }

    #[test]
    fn replica_plus_deltas_equals_source(obs in observations(), cuts in prop::collection::vec(any::<prop::sample::Index>(), 0..5)) {
        let mut source = LandmarkComplex::new();
        let mut replica = LandmarkComplex::new();
        let mut sync_points: Vec<usize> = cuts.iter().map(|c| c.index(obs.len() + 1)).collect();
        sync_points.sort_unstable();
        for (i, o) in obs.iter().enumerate() {
            if sync_points.contains(&i) {
                replica.apply_delta(&source.delta_since(replica.version())).unwrap();
            }
            source.insert_observation(o).unwrap();
        }
        replica.apply_delta(&source.delta_since(replica.version())).unwrap();
        prop_assert_eq!(&replica, &source);
        prop_assert_eq!(replica.simplices(), source.simplices());
        prop_assert_eq!(replica.counts(), source.counts());
    }

    #[test]
    fn reinsertion_changes_nothing(obs in observations()) {
        let mut c = LandmarkComplex::new();
        for o in &obs { c.insert_observation(o).unwrap(); }
        let before = c.clone();
        for o in &obs {
            prop_assert!(c.insert_observation(o).unwrap().is_empty());
        }
        prop_assert_eq!(&c, &before);
        prop_assert_eq!(c.version(), before.version());
    }

    #[test]
    fn every_stored_simplex_has_all_its_faces(obs in observations()) {
        let mut c = LandmarkComplex::new();
        for o in &obs { c.insert_observation(o).unwrap(); }
        prop_assert!(c.is_closed_under_faces());
        let total: u64 = c.counts().iter().sum();
        prop_assert_eq!(total, c.version());
    }

    #[test]
    fn curve_never_decreases(obs in observations()) {
        let mut c = LandmarkComplex::new();
        for o in &obs { c.insert_observation(o).unwrap(); }
        prop_assert_eq!(c.curve().len(), obs.len());
        for w in c.curve().windows(2) {
            for (before, after) in w[0].iter().zip(&w[1]) { prop_assert!(before <= after); }
        }
    }
}
