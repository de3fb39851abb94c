//! One exchange with the server each: a flush of the outbox
//! (`POST /v1/observations`), a page of `GET /complex?since=V`, or peers'
//! observations handed over (`POST /v1/relay`). Every
//! answer is read within its cap ([`read_answer`]) and checked before the
//! outbox or the replica takes anything from it.

use std::error::Error;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use lcx_proto::agent_api::ServerCondition;
use lcx_proto::server_api::{
    CODE_SEQ_CONFLICT, ComplexSnapshot, ErrorBody, MAX_BATCH_OBSERVATIONS, ObservationAck,
};
use lcx_proto::team::{RelayAck, RelayBatch};

use super::{Shared, UplinkConfig, UplinkError};
use crate::answer::{Answer, read_answer};
use crate::auth::with_token;
use crate::metrics::AgentMetrics;
use crate::outbox::{MAX_REPLICA_SIMPLICES, Outbox};

/// Sends `request` and reads its answer within the caps, counting the bytes
/// read (of an answer cut at its cap too).
async fn exchange(
    shared: &Shared,
    request: reqwest::RequestBuilder,
) -> Result<Answer, UplinkError> {
    let resp = request.send().await?;
    let read = read_answer(resp).await;
    let bytes = match &read {
        Ok(answer) => answer.body.len(),
        Err(e) => e.bytes_read(),
    };
    AgentMetrics::add(&shared.metrics.bytes_down, bytes as u64);
    Ok(read?)
}

/// POSTs `body` as JSON to the server's `path` with the agent's token and
/// the request timeout, counting the request and its bytes up.
async fn post_json(
    shared: &Shared,
    config: &UplinkConfig,
    client: &reqwest::Client,
    path: &str,
    body: &impl serde::Serialize,
) -> Result<Answer, UplinkError> {
    let body = serde_json::to_vec(body)?;
    let m = &shared.metrics;
    AgentMetrics::add(&m.requests, 1);
    AgentMetrics::add(&m.bytes_up, body.len() as u64);
    let request = with_token(
        client.post(format!("{}{path}", config.server)),
        &config.token,
    )
    .timeout(config.request_timeout)
    .header(reqwest::header::CONTENT_TYPE, "application/json")
    .body(body);
    exchange(shared, request).await
}

/// An error's body for a message: its first 300 bytes.
fn body_text(body: &[u8]) -> String {
    String::from_utf8_lossy(&body[..body.len().min(300)]).into_owned()
}

/// The error an answer to `POST /v1/observations` other than a success
/// stands for: a refusal for good (a token's 401/403, a `seq_conflict`), or
/// one to retry (a `since` ahead of the server first marks the replica for
/// a rebuild).
fn check_post_status(shared: &Shared, answer: &Answer) -> Result<(), UplinkError> {
    let (status, bytes) = (answer.status, &answer.body[..]);
    if status == reqwest::StatusCode::UNAUTHORIZED || status == reqwest::StatusCode::FORBIDDEN {
        // The server checks tokens and this agent's is missing or another's.
        let body: Option<ErrorBody> = serde_json::from_slice(bytes).ok();
        return Err(UplinkError::Refused(body.map_or_else(
            || format!("{status}"),
            |b| format!("{status}: {}", b.error),
        )));
    }
    if status == reqwest::StatusCode::CONFLICT {
        let body: Option<ErrorBody> = serde_json::from_slice(bytes).ok();
        if let Some(body) = body.filter(|b| b.code.as_deref() == Some(CODE_SEQ_CONFLICT)) {
            // Another observation is stored under one of our seqs.
            return Err(UplinkError::Refused(body.error));
        }
        // Our `since` is ahead of the server: rebuild the replica, then resend.
        shared.mark_resync(ServerCondition::AheadOfServer);
    }
    if !status.is_success() {
        return Err(UplinkError::Status {
            status: status.as_u16(),
            body: body_text(bytes),
        });
    }
    Ok(())
}

/// One `POST /v1/observations` carrying the whole outbox.
pub(super) async fn flush_once(
    shared: &Shared,
    config: &UplinkConfig,
    client: &reqwest::Client,
    batch_no: u64,
) -> Result<(), UplinkError> {
    let (batch, prev_sent) = {
        let mut ob = shared.outbox();
        let Some(batch) = ob.batch(batch_no) else {
            return Ok(());
        };
        let up_to = batch.observations.last().map_or(0, |o| o.seq);
        (batch, ob.mark_sent(up_to))
    };
    let up_to = batch.observations.last().map_or(0, |o| o.seq);
    let sent = batch.observations.len();
    // observations sent before may have reached the server already (lost answer)
    let resent = batch
        .observations
        .iter()
        .filter(|o| o.seq <= prev_sent)
        .count() as u64;
    let since = batch.since;
    let m = &shared.metrics;
    let answer = post_json(shared, config, client, "/v1/observations", &batch).await?;
    check_post_status(shared, &answer)?;
    let ack: ObservationAck = serde_json::from_slice(&answer.body)?;
    if ack.accepted.checked_add(ack.duplicates) != Some(sent as u64) {
        // not an account of this request: nothing of it is acknowledged
        return Err(UplinkError::Inconsistent {
            accepted: ack.accepted,
            duplicates: ack.duplicates,
            sent,
        });
    }
    if ack.duplicates > resent {
        // The server already held (agent, seq) pairs this agent never sent:
        // another agent, or an earlier run, used the same id on this database.
        AgentMetrics::add(&m.seq_collisions, ack.duplicates - resent);
        tracing::error!(
            agent = batch.agent,
            duplicates = ack.duplicates,
            resent,
            "the server already had observations under this agent id that this agent never sent: they were not counted. \
             Use a fresh server database per run, or give each agent a distinct --agent-id"
        );
    }
    let out = {
        let mut ob = shared.outbox();
        let was_full = ob.replica_full();
        let out = ob.acknowledge(up_to, since, &ack);
        note_full(shared, was_full, &ob);
        m.pending.store(ob.pending_len() as u64, Relaxed);
        m.set_replica(ob.replica());
        out
    };
    if let Some(refused) = &out.update_refused {
        m.note_condition(refused.condition());
        tracing::debug!(
            error = refused as &dyn Error,
            "the ack's update does not fit the replica; resyncing from version 0"
        );
    }
    if out.acked > 0 {
        log_ack(config, batch.agent, up_to);
    }
    AgentMetrics::add(&m.observations_acked, out.acked as u64);
    tracing::debug!(batch = batch_no, acked = out.acked, version = ack.version, added = ?ack.added, "observations acknowledged");
    Ok(())
}

/// One page of `GET /complex?since=V`: from version 0 into a fresh replica
/// when `from_zero` (a resync), else after the replica's version. A page
/// that says `more` must bring something new.
pub(super) async fn pull_page(
    shared: &Shared,
    config: &UplinkConfig,
    client: &reqwest::Client,
    from_zero: bool,
) -> Result<(), UplinkError> {
    let m = &shared.metrics;
    let since = if from_zero {
        0
    } else {
        shared.outbox().replica().version()
    };
    AgentMetrics::add(&m.requests, 1);
    let request = with_token(
        client.get(format!("{}/complex?since={since}", config.server)),
        &config.token,
    )
    .timeout(config.request_timeout.max(Duration::from_secs(5)));
    let answer = exchange(shared, request).await?;
    if !answer.status.is_success() {
        if answer.status == reqwest::StatusCode::CONFLICT {
            // our version is ahead of the server's: another database
            shared.mark_resync(ServerCondition::AheadOfServer);
        }
        return Err(UplinkError::Status {
            status: answer.status.as_u16(),
            body: body_text(&answer.body),
        });
    }
    let snap: ComplexSnapshot = serde_json::from_slice(&answer.body)?;
    let delta = snap.update.ok_or(UplinkError::NoUpdate)?;
    let mut ob = shared.outbox();
    let was_full = ob.replica_full() && !from_zero;
    if from_zero {
        ob.reset_replica(&delta, snap.more)?;
        AgentMetrics::add(&m.resyncs, 1);
    } else {
        if let Err(refused) = ob.apply_page(&delta, snap.more) {
            drop(ob);
            m.note_condition(refused.condition());
            tracing::debug!(
                error = &refused as &dyn Error,
                "the server's page does not fit the replica; resyncing from version 0"
            );
            return Ok(());
        }
        if snap.more && !ob.replica_full() && ob.replica().version() == since {
            return Err(UplinkError::NoProgress { version: since });
        }
        tracing::debug!(
            version = ob.replica().version(),
            more = snap.more,
            "replica page pulled"
        );
    }
    note_full(shared, was_full, &ob);
    m.set_replica(ob.replica());
    Ok(())
}

/// Records (once each time it fills) that the replica holds all it takes.
fn note_full(shared: &Shared, was_full: bool, ob: &Outbox) {
    if was_full || !ob.replica_full() {
        return;
    }
    shared.metrics.note_condition(ServerCondition::ReplicaFull);
    tracing::warn!(
        simplices = MAX_REPLICA_SIMPLICES,
        "the server's complex is larger than the replica holds; it keeps the first simplices and pulls no more"
    );
}

/// Appends the acknowledgement to `--acks-log`, if there is one; a failed
/// write is logged, and the run goes on.
fn log_ack(config: &UplinkConfig, agent: u64, acked_through: u64) {
    use std::io::Write as _;
    let Some(log) = &config.acks_log else {
        return;
    };
    let record = lcx_proto::agent_api::AckRecord {
        agent,
        acked_through,
    };
    let mut line = serde_json::to_vec(&record).unwrap_or_default();
    line.push(b'\n');
    let mut file = log.lock().unwrap_or_else(|e| e.into_inner());
    if let Err(e) = file.write_all(&line) {
        tracing::warn!(error = %e, "cannot append to the acknowledgements log");
    }
}

/// One `POST /v1/relay` of the oldest waiting peers' observations (at most
/// a batch). Those whose every face the replica (the base's complex, as
/// the last answers brought it) holds already add nothing at the base and
/// leave the queue unsent, counted as skipped, as the outbox drops an own
/// observation that adds nothing. Answered, the rest leave the queue,
/// counted as accepted or refused; a batch the server calls malformed (422)
/// or conflicting (409) leaves it too, counted as refused, so one bad
/// observation cannot stall the rest.
pub(super) async fn relay_once(
    shared: &Shared,
    config: &UplinkConfig,
    client: &reqwest::Client,
) -> Result<(), UplinkError> {
    let observations: Vec<_> = {
        let ob = shared.outbox();
        let mut relay = shared.relay();
        let before = relay.waiting.len();
        relay.waiting.retain(|o| !ob.known_to_replica(&o.landmarks));
        relay.skipped += (before - relay.waiting.len()) as u64;
        relay
            .waiting
            .iter()
            .take(MAX_BATCH_OBSERVATIONS)
            .cloned()
            .collect()
    };
    let sent = observations.len();
    if sent == 0 {
        return Ok(());
    }
    let batch = RelayBatch {
        relayer: shared.outbox().agent(),
        observations,
    };
    let answer = post_json(shared, config, client, "/v1/relay", &batch).await?;
    let status = answer.status;
    let (accepted, refused) = if status == reqwest::StatusCode::CONFLICT
        || status == reqwest::StatusCode::UNPROCESSABLE_ENTITY
    {
        tracing::warn!(%status, body = %body_text(&answer.body), "the server would not take relayed observations; dropped");
        (0, sent as u64)
    } else {
        check_post_status(shared, &answer)?;
        let ack: RelayAck = serde_json::from_slice(&answer.body)?;
        let counted = ack
            .accepted
            .checked_add(ack.duplicates)
            .and_then(|n| n.checked_add(ack.refused));
        if counted != Some(sent as u64) {
            return Err(UplinkError::Inconsistent {
                accepted: ack.accepted,
                duplicates: ack.duplicates,
                sent,
            });
        }
        (ack.accepted, ack.refused)
    };
    let mut relay = shared.relay();
    let done = sent.min(relay.waiting.len());
    relay.waiting.drain(..done);
    relay.accepted += accepted;
    relay.refused += refused;
    Ok(())
}
