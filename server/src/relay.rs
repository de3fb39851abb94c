//! `POST /v1/relay` (radio mode): observations one robot carries to the
//! server for others. The batch is checked as a whole for its shape (as a
//! `POST /v1/observations` is: a malformed one is a 422); each observation
//! is then checked for its maker's tag ([`lcx_common::seal`]) under the
//! maker's token, and one whose tag does not check out is refused and
//! counted, not stored. A server without tokens takes every observation,
//! as it takes every post.

use std::collections::HashSet;

use lcx_proto::LandmarkComplex;
use lcx_proto::server_api::{MAX_AGENT_ID, MAX_BATCH_OBSERVATIONS, MAX_SEQ, MAX_TICK};
use lcx_proto::team::RelayBatch;

use crate::error::AppError;
use crate::state::AppState;
use crate::store::StoredObservation;

/// A relay batch as rows to store.
pub(crate) struct RelayRows {
    pub rows: Vec<StoredObservation>,
    /// Observations whose tag did not check out.
    pub refused: u64,
    /// Observations named twice in the batch (stored once).
    pub repeated: u64,
}

/// Checks `batch` and keeps the observations whose tags check out.
pub(crate) fn relay_rows(state: &AppState, batch: RelayBatch) -> Result<RelayRows, AppError> {
    let n = batch.observations.len();
    if n == 0 || n > MAX_BATCH_OBSERVATIONS {
        return Err(AppError::BadRequest(format!(
            "a relay batch holds 1 to {MAX_BATCH_OBSERVATIONS} observations, this one holds {n}"
        )));
    }
    let mut out = RelayRows {
        rows: Vec::with_capacity(n),
        refused: 0,
        repeated: 0,
    };
    let mut seen: HashSet<(u64, u64)> = HashSet::new();
    for (i, obs) in batch.observations.into_iter().enumerate() {
        let (origin, seq) = (obs.origin, obs.seq);
        if origin > MAX_AGENT_ID || seq > MAX_SEQ || obs.tick.is_some_and(|t| t > MAX_TICK) {
            return Err(AppError::BadRequest(format!(
                "observation {i} ({origin}, {seq}): origin, seq and tick must be at most {MAX_AGENT_ID}, {MAX_SEQ} and {MAX_TICK}"
            )));
        }
        let landmarks = LandmarkComplex::validate_observation(&obs.landmarks)
            .map_err(|e| AppError::BadRequest(format!("observation {i} ({origin}, {seq}): {e}")))?;
        if !state.tag_checks(origin, seq, &landmarks, obs.tick, obs.tag.as_deref()) {
            out.refused += 1;
            continue;
        }
        if !seen.insert((origin, seq)) {
            // a tag that checks out names one observation: this is it again
            out.repeated += 1;
            continue;
        }
        out.rows.push(StoredObservation {
            agent: origin,
            seq,
            landmarks,
            tick: obs.tick,
            requests: 0,
            bytes: 0,
        });
    }
    Ok(out)
}
