//! The live stream of the complex's changes (`GET /complex/stream`, server-sent
//! events) and the viewer page that draws it (`GET /viewer`).
//!
//! A stream starts at the client's version (`?since=V`, or the
//! `Last-Event-ID` a reconnecting browser sends, which wins) and sends the
//! log from there in pages of at most [`PAGE_SIMPLICES`], then, once caught
//! up, an event at most every [`FOLLOW_INTERVAL`] with every commit since.
//! Each client has a feeder task and a queue of [`QUEUE_EVENTS`] events: a
//! client that leaves its queue full for the write timeout
//! ([`crate::serve::Limits::write_timeout`]) is dropped and its connection
//! closed, so a slow viewer costs at most a few pages of memory, and its
//! connection place only that long, and never holds anything the agents
//! need. At most [`MAX_STREAMS`] streams are open
//! at once; more are answered 503.

use std::collections::BTreeMap;
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::Extension;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse};
use futures_util::Stream;
use lcx_proto::Delta;
use lcx_proto::server_api::StreamEvent;
use serde::Deserialize;
use tokio::sync::mpsc;

use crate::error::AppError;
use crate::serve::Closer;
use crate::state::{AppState, MAX_STREAMS};

/// Most simplices one event carries (a page is about 30 KB of JSON).
pub const PAGE_SIMPLICES: u64 = 2048;
/// Events queued for one client before its feeder waits.
pub const QUEUE_EVENTS: usize = 4;
/// Once caught up, a stream sends at most one event per this interval (each
/// carrying every commit since the last), so the cost of a viewer does not
/// grow with the commit rate.
pub const FOLLOW_INTERVAL: Duration = Duration::from_millis(100);
/// Agents listed per event.
const MAX_AGENTS_LISTED: usize = 64;

/// The viewer: one page, its script and style inline, no third-party code.
const VIEWER_HTML: &str = include_str!("viewer.html");

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamQuery {
    /// The version the client already has (0: everything).
    since: Option<u64>,
}

/// `GET /complex/stream?since=V`.
pub async fn stream_complex(
    State(state): State<AppState>,
    closer: Option<Extension<Closer>>,
    headers: HeaderMap,
    query: Result<Query<StreamQuery>, QueryRejection>,
) -> Result<impl IntoResponse, AppError> {
    let Query(query) = query?;
    let resume = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    let since = resume.or(query.since).unwrap_or(0);
    let version = state.global().complex.version();
    if since > version {
        return Err(AppError::AheadOfServer { since, version });
    }
    let Some(permit) = state.stream_permit() else {
        return Err(AppError::Rejected {
            status: StatusCode::SERVICE_UNAVAILABLE,
            message: format!("{MAX_STREAMS} live streams are open already; try again later"),
        });
    };
    let (tx, rx) = mpsc::channel(QUEUE_EVENTS);
    let closer = closer.map(|Extension(c)| c);
    tokio::spawn(async move {
        if let Fed::TooSlow = feed(state, since, tx).await
            && let Some(closer) = closer
        {
            // its answer is stuck behind what it did not read: end the
            // connection itself, or it would hold its place for good
            metrics::counter!("lcx_connections_write_timeouts_total").increment(1);
            closer.close();
        }
        drop(permit);
    });
    let stream = events(rx);
    Ok((
        [(header::CACHE_CONTROL, "no-cache")],
        Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))),
    ))
}

fn events(rx: mpsc::Receiver<Event>) -> impl Stream<Item = Result<Event, Infallible>> {
    futures_util::stream::unfold(rx, |mut rx| async move {
        rx.recv().await.map(|event| (Ok(event), rx))
    })
}

/// Why a feed ended.
enum Fed {
    /// The client left its queue full for the write timeout.
    TooSlow,
    /// The client went, or the server stops.
    Ended,
}

/// Sends the log after `from` page by page, then, at most every
/// [`FOLLOW_INTERVAL`], everything committed since, until the client goes,
/// is too slow, or the server stops.
async fn feed(state: AppState, mut from: u64, tx: mpsc::Sender<Event>) -> Fed {
    let slow = state.write_timeout();
    let mut versions = state.versions();
    let mut stopping = state.stopping();
    let mut first = true;
    loop {
        loop {
            let Some((event, to)) = page(&state, from, first) else {
                break;
            };
            first = false;
            match tx.send_timeout(event, slow).await {
                Ok(()) => from = to,
                Err(mpsc::error::SendTimeoutError::Timeout(_)) => {
                    tracing::info!(at = from, "a live stream's client fell behind: dropped");
                    metrics::counter!("lcx_stream_dropped_slow_total").increment(1);
                    return Fed::TooSlow;
                }
                Err(mpsc::error::SendTimeoutError::Closed(_)) => return Fed::Ended,
            }
        }
        tokio::select! {
            changed = versions.changed() => if changed.is_err() { return Fed::Ended },
            _ = stopping.wait_for(|&stop| stop) => return Fed::Ended,
            () = tx.closed() => return Fed::Ended,
        }
        // Commits come in bursts (thousands a second); a viewer needs a few
        // events a second, each carrying everything since the last.
        tokio::time::sleep(FOLLOW_INTERVAL).await;
    }
}

/// The next event after `from` (`None` when there is nothing new, unless it
/// is the stream's first event, which always goes: the client learns the
/// totals at once).
fn page(state: &AppState, from: u64, first: bool) -> Option<(Event, u64)> {
    let global = state.global();
    let complex = &global.complex;
    let version = complex.version();
    if version <= from && !first {
        return None;
    }
    let from = from.min(version);
    let to = version.min(from + PAGE_SIMPLICES);
    if let Some(data) = state.cached_page(from, version) {
        drop(global);
        return Some((event(&data, to), to));
    }
    let update = Delta {
        from,
        to,
        simplices: complex.simplices()[from as usize..to as usize].to_vec(),
    };
    // the lowest ids, without sorting every agent id a client ever used
    let mut agents = BTreeMap::new();
    for (&agent, &n) in &global.agent_observations {
        agents.insert(agent, n);
        if agents.len() > MAX_AGENTS_LISTED {
            agents.pop_last();
        }
    }
    let body = StreamEvent {
        update,
        version,
        observations: complex.observations(),
        counts: complex.counts().into(),
        betti: complex.betti().map(|b| [b.b0, b.b1]),
        requests: global.requests_total,
        bytes: global.bytes_total,
        agents,
    };
    drop(global);
    let data: Arc<str> = serde_json::to_string(&body)
        .expect("a stream event serialises")
        .into();
    state.cache_page(from, version, Arc::clone(&data));
    Some((event(&data, to), to))
}

fn event(data: &str, to: u64) -> Event {
    Event::default()
        .event("delta")
        .id(to.to_string())
        .data(data)
}

/// `GET /viewer`: the live page (see `viewer.html`).
pub async fn viewer() -> Html<&'static str> {
    Html(VIEWER_HTML)
}
