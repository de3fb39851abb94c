//! `GET /complex`: the complex page by page (`?since=V`, at most
//! [`MAX_DELTA_SIMPLICES`] simplices an answer), or whole, for inspection.
//!
//! What one request may cost is bounded (docs/reliability.md, D3): a page is built
//! under the read lock in time proportional to its size; a whole-complex
//! answer (about 16 bytes per simplex to gather and 16 to write) is built
//! on a blocking thread, at most [`MAX_WHOLE_COMPLEX`] at once, and its
//! place is held until its last byte is sent, so slow readers cannot pile
//! up copies of it; a client that takes nothing of it for the write
//! timeout ([`crate::serve::Limits::write_timeout`]) is cut, and the place
//! is free again.

use std::fmt::Write as _;

use axum::Json;
use axum::body::{Body, Bytes};
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use lcx_proto::Simplex;
use lcx_proto::server_api::{ComplexSnapshot, MAX_DELTA_SIMPLICES};
use serde::Deserialize;

use crate::error::AppError;
use crate::state::AppState;
#[cfg(doc)]
use crate::state::MAX_WHOLE_COMPLEX;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComplexQuery {
    /// When given, answer with the changes after this version instead of
    /// the whole complex.
    since: Option<u64>,
    /// With `since`: most simplices in the answer (at most, and by default,
    /// [`MAX_DELTA_SIMPLICES`]); `more: true` says there are others.
    limit: Option<usize>,
}

/// Bytes per chunk of a whole-complex answer.
const CHUNK_BYTES: usize = 64 * 1024;

pub async fn get_complex(
    State(state): State<AppState>,
    query: Result<Query<ComplexQuery>, QueryRejection>,
) -> Result<Response, AppError> {
    let Query(query) = query?;
    let Some(since) = query.since else {
        if query.limit.is_some() {
            return Err(AppError::BadQuery(
                "limit pages a delta: give it with since".into(),
            ));
        }
        return whole_complex(state).await;
    };
    let limit = query.limit.unwrap_or(MAX_DELTA_SIMPLICES);
    if !(1..=MAX_DELTA_SIMPLICES).contains(&limit) {
        return Err(AppError::BadQuery(format!(
            "limit must be in 1..={MAX_DELTA_SIMPLICES}, got {limit}"
        )));
    }
    let global = state.global();
    let complex = &global.complex;
    let version = complex.version();
    if since > version {
        return Err(AppError::AheadOfServer { since, version });
    }
    let page = complex.delta_page(since, limit);
    let snapshot = ComplexSnapshot {
        version,
        observations: complex.observations(),
        counts: complex.counts().into(),
        simplices: None,
        more: page.to < version,
        update: Some(page),
    };
    drop(global);
    Ok(Json(snapshot).into_response())
}

/// The whole complex as a [`ComplexSnapshot`] with `simplices`, streamed in
/// chunks while it holds one of the [`MAX_WHOLE_COMPLEX`] places.
async fn whole_complex(state: AppState) -> Result<Response, AppError> {
    let place = state.whole_complex_permit().await?;
    let json = tokio::task::spawn_blocking(move || whole_complex_json(&state))
        .await
        .map_err(|_| AppError::Busy("building the whole complex failed".into()))?;
    let json = Bytes::from(json);
    let chunks = futures_util::stream::unfold(
        (json, 0usize, Some(place)),
        |(json, at, mut place)| async move {
            if at >= json.len() {
                // the last byte is out: the place is free again
                place.take();
                return None;
            }
            let end = (at + CHUNK_BYTES).min(json.len());
            let chunk = json.slice(at..end);
            Some((Ok::<_, std::convert::Infallible>(chunk), (json, end, place)))
        },
    );
    Ok((
        [(header::CONTENT_TYPE, "application/json")],
        Body::from_stream(chunks),
    )
        .into_response())
}

/// Copies the sorted simplices out under the read lock, then writes the
/// JSON without it.
fn whole_complex_json(state: &AppState) -> String {
    let (version, observations, counts, by_dim) = {
        let global = state.global();
        let c = &global.complex;
        let by_dim = [0, 1, 2].map(|dim| c.simplices_of_dim(dim));
        (c.version(), c.observations(), c.counts(), by_dim)
    };
    let total: usize = by_dim.iter().map(Vec::len).sum();
    let mut out = String::with_capacity(128 + 24 * total);
    let _ = write!(
        out,
        r#"{{"version":{version},"observations":{observations},"counts":{{"0":{},"1":{},"2":{}}},"simplices":{{"#,
        counts[0], counts[1], counts[2]
    );
    for (dim, simplices) in by_dim.iter().enumerate() {
        if dim > 0 {
            out.push(',');
        }
        let _ = write!(out, r#""{dim}":["#);
        for (i, s) in simplices.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            let _ = match *s {
                Simplex::Vertex(a) => write!(out, "[{a}]"),
                Simplex::Edge(a, b) => write!(out, "[{a},{b}]"),
                Simplex::Triangle(a, b, c) => write!(out, "[{a},{b},{c}]"),
            };
        }
        out.push(']');
    }
    out.push_str("}}");
    out
}
