//! The server's request decoder on arbitrary bytes: `ObservationBatch`,
//! `PlanRequest` and `Delta` through serde_json (what `routes::parse_json`
//! and the agent's uplink run), then the batch's validation and insertion
//! as the server does them. Crashes on a panic or a broken invariant:
//! - a decoded value writes back as JSON that decodes to the same value;
//! - `validate_observation` and `insert_observation` agree, the ids it
//!   returns are sorted, distinct and in range, and a refused observation
//!   changes nothing;
//! - the complex the batch built is closed under faces, with counts that
//!   match its log, and a replica fed its delta equals it.

#![no_main]

use lcx_proto::complex::{MAX_LANDMARK_ID, MAX_OBSERVATION_LANDMARKS};
use lcx_proto::server_api::{ObservationBatch, PlanRequest};
use lcx_proto::{Delta, LandmarkComplex};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(batch) = serde_json::from_slice::<ObservationBatch>(data) {
        let text = serde_json::to_vec(&batch).unwrap();
        assert_eq!(
            serde_json::from_slice::<ObservationBatch>(&text).unwrap(),
            batch
        );
        let mut complex = LandmarkComplex::new();
        for obs in &batch.observations {
            let (version, observations) = (complex.version(), complex.observations());
            match LandmarkComplex::validate_observation(&obs.landmarks) {
                Ok(ids) => {
                    assert!(ids.windows(2).all(|w| w[0] < w[1]));
                    assert!(ids.len() <= MAX_OBSERVATION_LANDMARKS);
                    assert!(
                        ids.iter()
                            .all(|&id| id <= MAX_LANDMARK_ID && obs.landmarks.contains(&id))
                    );
                    assert!(obs.landmarks.iter().all(|id| ids.binary_search(id).is_ok()));
                    let added = complex.insert_observation(&obs.landmarks).unwrap();
                    let grew: u64 = added.new.iter().sum();
                    assert_eq!(complex.version(), version + grew);
                    assert_eq!(complex.observations(), observations + 1);
                }
                Err(_) => {
                    assert!(complex.insert_observation(&obs.landmarks).is_err());
                    assert_eq!(
                        (complex.version(), complex.observations()),
                        (version, observations)
                    );
                }
            }
        }
        assert!(complex.is_closed_under_faces());
        let mut per_dim = [0u64; 3];
        for s in complex.simplices() {
            per_dim[s.dim()] += 1;
        }
        assert_eq!(per_dim, complex.counts());
        let mut replica = LandmarkComplex::new();
        replica.apply_delta(&complex.delta_since(0)).unwrap();
        assert_eq!(replica, complex);
        assert_eq!(replica.betti(), complex.betti());
    }
    if let Ok(plan) = serde_json::from_slice::<PlanRequest>(data) {
        let text = serde_json::to_vec(&plan).unwrap();
        assert_eq!(serde_json::from_slice::<PlanRequest>(&text).unwrap(), plan);
        let _ = LandmarkComplex::validate_observation(&plan.visible);
    }
    if let Ok(delta) = serde_json::from_slice::<Delta>(data) {
        for s in &delta.simplices {
            let ids = s.ids();
            assert!(
                ids.windows(2).all(|w| w[0] < w[1]) && ids.iter().all(|&id| id <= MAX_LANDMARK_ID)
            );
        }
        let text = serde_json::to_vec(&delta).unwrap();
        assert_eq!(serde_json::from_slice::<Delta>(&text).unwrap(), delta);
    }
});
