//! The HTTP routes. Every handler answers JSON; every failure is an
//! [`AppError`] with a `{"error": ...}` body.

use axum::body::Body;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, Uri, header};
use axum::response::IntoResponse;
use axum::routing::{get, post};
use axum::{Json, Router};
use lcx_proto::LandmarkComplex;
use lcx_proto::server_api::{
    Curve, DEFAULT_OBSERVATION_PAGE, HEALTH_DEGRADED, HEALTH_OK, Health, HomologyReport,
    MAX_AGENT_ID, MAX_BATCH_OBSERVATIONS, MAX_BODY_BYTES, MAX_DELTA_SIMPLICES,
    MAX_OBSERVATION_PAGE, MAX_SEQ, MAX_TICK, ObservationAck, ObservationBatch, ObservationPage,
};
use lcx_proto::team::{RelayAck, RelayBatch};
use serde::Deserialize;
use tokio::sync::oneshot;

use crate::error::AppError;
use crate::ingest::WriteJob;
use crate::lcca;
use crate::relay::{RelayRows, relay_rows};
use crate::serve::ReservedPlace;
use crate::state::AppState;
use crate::store::{Reader, StoredObservation};
use crate::telemetry;

/// The server's router over `state`.
pub fn app(state: AppState) -> Router {
    Router::new()
        .route("/v1/observations", post(post_observations))
        .route("/v1/relay", post(post_relay))
        .route("/complex", get(crate::snapshot::get_complex))
        .route("/complex/curve", get(get_curve))
        .route("/complex/homology", get(get_homology))
        .route("/complex/stream", get(crate::stream::stream_complex))
        .route("/observations", get(get_observations))
        .route("/viewer", get(crate::stream::viewer))
        .route("/v1/lcca/plan", post(lcca_plan))
        .route("/healthz", get(healthz))
        .route("/metrics", get(metrics_page))
        .route_layer(axum::middleware::from_fn(telemetry::track))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(axum::middleware::from_fn_with_state(state.clone(), admit))
        .layer(axum::middleware::from_fn(telemetry::limit_request_head))
        .with_state(state)
}

/// On a connection place kept for the agents ([`ReservedPlace`]): writes
/// with a token this server knows (any write on a server without tokens),
/// an agent's page of the log (`GET /complex?since=V` with its token),
/// `/healthz` and `/metrics` are served; anything else is a 503 `busy` and
/// the connection is closed, so the place is free again at once.
async fn admit(
    State(state): State<AppState>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    if req.extensions().get::<ReservedPlace>().is_none() {
        return next.run(req).await;
    }
    let path = req.uri().path();
    let kept = match *req.method() {
        Method::POST => {
            matches!(path, "/v1/observations" | "/v1/lcca/plan") && state.is_writer(req.headers())
        }
        Method::GET | Method::HEAD => {
            matches!(path, "/healthz" | "/metrics")
                || (path == "/complex"
                    && req
                        .uri()
                        .query()
                        .is_some_and(|q| q.split('&').any(|p| p.starts_with("since=")))
                    && state.is_agent(req.headers()))
        }
        _ => false,
    };
    if kept {
        return next.run(req).await;
    }
    metrics::counter!("lcx_connections_refused_total").increment(1);
    let mut answer = AppError::Busy(
        "every connection place for reads is taken (the rest are kept for the agents' writes \
         and /healthz); retry later"
            .into(),
    )
    .into_response();
    let headers = answer.headers_mut();
    headers.insert(header::CONNECTION, HeaderValue::from_static("close"));
    headers.insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
    answer
}

/// No route: a JSON 404, counted under `route="unmatched"`.
async fn not_found(method: axum::http::Method, uri: Uri) -> AppError {
    telemetry::count_unrouted(&method, StatusCode::NOT_FOUND);
    AppError::NotFound(uri.path().to_owned())
}

/// A route that exists, with another method: a JSON 405, counted likewise.
async fn method_not_allowed(method: axum::http::Method, uri: Uri) -> AppError {
    telemetry::count_unrouted(&method, StatusCode::METHOD_NOT_ALLOWED);
    AppError::MethodNotAllowed {
        method: method.to_string(),
        path: uri.path().to_owned(),
    }
}

/// Reads a request body of at most [`MAX_BODY_BYTES`] within `timeout`,
/// copying each chunk as it arrives: a body trickling in a byte at a time
/// then costs its own length, not a read buffer per byte (docs/reliability.md, D1).
async fn read_body(
    headers: &HeaderMap,
    body: Body,
    timeout: std::time::Duration,
) -> Result<Vec<u8>, AppError> {
    use http_body_util::BodyExt;
    let too_large = || AppError::Rejected {
        status: StatusCode::PAYLOAD_TOO_LARGE,
        message: format!("a request body holds at most {MAX_BODY_BYTES} bytes"),
    };
    let announced = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<usize>().ok());
    if announced.is_some_and(|n| n > MAX_BODY_BYTES) {
        return Err(too_large());
    }
    let mut out = Vec::with_capacity(announced.unwrap_or(0));
    let mut body = body;
    let read = async {
        while let Some(frame) = body.frame().await {
            let frame = frame.map_err(|e| AppError::Rejected {
                status: StatusCode::BAD_REQUEST,
                message: format!("cannot read the request body: {e}"),
            })?;
            if let Some(data) = frame.data_ref() {
                if out.len() + data.len() > MAX_BODY_BYTES {
                    return Err(too_large());
                }
                out.extend_from_slice(data);
            }
        }
        Ok(())
    };
    match tokio::time::timeout(timeout, read).await {
        Ok(result) => result?,
        Err(_) => {
            metrics::counter!("lcx_request_body_timeouts_total").increment(1);
            return Err(AppError::Rejected {
                status: StatusCode::REQUEST_TIMEOUT,
                message: format!(
                    "the request body did not arrive within {} s",
                    timeout.as_secs_f64()
                ),
            });
        }
    }
    Ok(out)
}

/// Parses a JSON body the way axum's `Json` does (415 without a JSON content
/// type, 400 for bad syntax, 422 for wrong types or unknown fields) while
/// keeping the body's size for the communication curve.
fn parse_json<T: serde::de::DeserializeOwned>(
    headers: &HeaderMap,
    body: &[u8],
) -> Result<T, AppError> {
    let is_json = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|mime| {
            // Media types are case-insensitive (RFC 9110, 8.3.1).
            let mime = mime.trim().to_ascii_lowercase();
            mime == "application/json"
                || (mime.starts_with("application/") && mime.ends_with("+json"))
        });
    if !is_json {
        return Err(AppError::Rejected {
            status: StatusCode::UNSUPPORTED_MEDIA_TYPE,
            message: "expected a request with `Content-Type: application/json`".into(),
        });
    }
    let mut de = serde_json::Deserializer::from_slice(body);
    let value = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let status = match e.inner().classify() {
            serde_json::error::Category::Data => StatusCode::UNPROCESSABLE_ENTITY,
            _ => StatusCode::BAD_REQUEST,
        };
        AppError::Rejected {
            status,
            message: format!("invalid JSON body: {e}"),
        }
    })?;
    de.end().map_err(|e| AppError::Rejected {
        status: StatusCode::BAD_REQUEST,
        message: format!("invalid JSON body: trailing data: {e}"),
    })?;
    Ok(value)
}

/// Checks a batch and turns it into rows; the error names the first problem.
fn validate(batch: ObservationBatch) -> Result<(u64, Vec<StoredObservation>), AppError> {
    if batch.observations.is_empty() {
        return Err(AppError::BadRequest(
            "a batch must hold at least one observation".into(),
        ));
    }
    if batch.observations.len() > MAX_BATCH_OBSERVATIONS {
        return Err(AppError::BadRequest(format!(
            "a batch holds at most {MAX_BATCH_OBSERVATIONS} observations, this one holds {}",
            batch.observations.len()
        )));
    }
    if batch.agent > MAX_AGENT_ID {
        return Err(AppError::BadRequest(format!(
            "agent id {} is out of range (0..={MAX_AGENT_ID})",
            batch.agent
        )));
    }
    let mut rows = Vec::with_capacity(batch.observations.len());
    // each seq's first position in the batch
    let mut seen: std::collections::HashMap<u64, usize> = std::collections::HashMap::new();
    for (i, obs) in batch.observations.into_iter().enumerate() {
        if obs.seq > MAX_SEQ {
            return Err(AppError::BadRequest(format!(
                "observation {i}: seq {} is out of range (0..={MAX_SEQ})",
                obs.seq
            )));
        }
        if let Some(tick) = obs.tick.filter(|&t| t > MAX_TICK) {
            return Err(AppError::BadRequest(format!(
                "observation {i} (seq {}): tick {tick} is out of range (0..={MAX_TICK})",
                obs.seq
            )));
        }
        let landmarks = LandmarkComplex::validate_observation(&obs.landmarks)
            .map_err(|e| AppError::BadRequest(format!("observation {i} (seq {}): {e}", obs.seq)))?;
        if let Some(&first) = seen.get(&obs.seq) {
            let earlier: &StoredObservation = &rows[first];
            if earlier.landmarks != landmarks {
                return Err(AppError::BadRequest(format!(
                    "observations {first} and {i} both name seq {} with other landmarks \
                     ({:?} and {:?}): a seq names one observation",
                    obs.seq, earlier.landmarks, landmarks
                )));
            }
        } else {
            seen.insert(obs.seq, i);
        }
        rows.push(StoredObservation {
            agent: batch.agent,
            seq: obs.seq,
            landmarks,
            tick: obs.tick,
            requests: 0,
            bytes: 0,
        });
    }
    Ok((batch.since, rows))
}

async fn post_observations(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Body,
) -> Result<Json<ObservationAck>, AppError> {
    let body = read_body(&headers, body, state.body_timeout()).await?;
    let batch = parse_json::<ObservationBatch>(&headers, &body)?;
    state.authorize(&headers, batch.agent)?;
    let bytes = body.len() as u64;
    let (since, observations) = validate(batch)?;
    let version = state.global().complex.version();
    if since > version {
        return Err(AppError::AheadOfServer { since, version });
    }
    let (reply, answer) = oneshot::channel();
    state
        .writer()
        .send(WriteJob {
            observations,
            bytes,
            reply,
        })
        .await
        .map_err(|_| AppError::ShuttingDown)?;
    let outcome = answer.await.map_err(|_| AppError::ShuttingDown)??;
    let (update, version) = {
        let global = state.global();
        let complex = &global.complex;
        (
            complex.delta_page(since, MAX_DELTA_SIMPLICES),
            complex.version(),
        )
    };
    Ok(Json(ObservationAck {
        version: version.max(outcome.version),
        accepted: outcome.accepted,
        duplicates: outcome.duplicates,
        added: outcome.added.new.into(),
        more: update.to < version,
        update,
    }))
}

/// `POST /v1/relay`: stores what checks out of another robot's
/// observations; a row that conflicts with a stored one is refused and the
/// rest committed.
async fn post_relay(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Body,
) -> Result<Json<RelayAck>, AppError> {
    let body = read_body(&headers, body, state.body_timeout()).await?;
    let batch = parse_json::<RelayBatch>(&headers, &body)?;
    state.authorize(&headers, batch.relayer)?;
    let RelayRows {
        mut rows,
        mut refused,
        repeated,
    } = relay_rows(&state, batch)?;
    let mut outcome = None;
    while !rows.is_empty() {
        let (reply, answer) = oneshot::channel();
        let job = WriteJob {
            observations: rows.clone(),
            bytes: body.len() as u64,
            reply,
        };
        state
            .writer()
            .send(job)
            .await
            .map_err(|_| AppError::ShuttingDown)?;
        match answer.await.map_err(|_| AppError::ShuttingDown)? {
            Ok(done) => {
                outcome = Some(done);
                break;
            }
            Err(crate::ingest::WriteFailure::Conflict(c)) => {
                rows.retain(|r| (r.agent, r.seq) != (c.agent, c.seq));
                refused += 1;
            }
            Err(failure) => return Err(failure.into()),
        }
    }
    let version = state.global().complex.version();
    Ok(Json(RelayAck {
        version: outcome.map_or(version, |o| o.version.max(version)),
        accepted: outcome.map_or(0, |o| o.accepted),
        duplicates: outcome.map_or(0, |o| o.duplicates) + repeated,
        refused,
    }))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CurveQuery {
    /// `json` (default) or `csv`.
    format: Option<String>,
}

async fn get_curve(
    State(state): State<AppState>,
    query: Result<Query<CurveQuery>, QueryRejection>,
) -> Result<axum::response::Response, AppError> {
    let Query(query) = query?;
    let global = state.global();
    let counts = global.complex.curve();
    let betti = global.complex.betti_curve();
    let curve = Curve {
        observations: counts.len() as u64,
        counts: counts.to_vec(),
        requests: global.communication.iter().map(|c| c[0]).collect(),
        bytes: global.communication.iter().map(|c| c[1]).collect(),
        b0: betti.iter().map(|b| b.b0).collect(),
        b1: betti.iter().map(|b| b.b1).collect(),
        ticks: global.ticks.clone(),
    };
    match query.format.as_deref() {
        None | Some("json") => Ok(Json(curve).into_response()),
        Some("csv") => Ok((
            [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
            curve.to_csv(),
        )
            .into_response()),
        Some(other) => Err(AppError::BadQuery(format!(
            "unknown format {other:?}: use json or csv"
        ))),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObservationsQuery {
    /// The cursor: the page starts after it (0, the default: the first
    /// stored observation).
    after: Option<u64>,
    /// Most observations in the page (1..=[`MAX_OBSERVATION_PAGE`],
    /// [`DEFAULT_OBSERVATION_PAGE`] by default).
    limit: Option<usize>,
}

/// One page of the stored observations in storage order, read from the
/// database on a connection of its own, off the async workers, at most
/// [`crate::state::MAX_STORE_READS`] pages at once.
async fn get_observations(
    State(state): State<AppState>,
    query: Result<Query<ObservationsQuery>, QueryRejection>,
) -> Result<Json<ObservationPage>, AppError> {
    let Query(query) = query?;
    let cursor = query.after.unwrap_or(0);
    let after = i64::try_from(cursor).map_err(|_| {
        AppError::BadQuery(format!(
            "after must be in 0..={} (a `next` of an earlier page), got {cursor}",
            i64::MAX
        ))
    })?;
    let limit = query.limit.unwrap_or(DEFAULT_OBSERVATION_PAGE);
    if !(1..=MAX_OBSERVATION_PAGE).contains(&limit) {
        return Err(AppError::BadQuery(format!(
            "limit must be in 1..={MAX_OBSERVATION_PAGE}, got {limit}"
        )));
    }
    let place = state.store_read_permit().await?;
    let path = state.db_path().to_owned();
    // one row past the page says whether more follow
    let mut rows = tokio::task::spawn_blocking(move || Reader::open(&path)?.page(after, limit + 1))
        .await
        .map_err(|e| AppError::StoreRead(Box::new(e)))?
        .map_err(|e| AppError::StoreRead(Box::new(e)))?;
    drop(place);
    let more = rows.len() > limit;
    rows.truncate(limit);
    let next = rows.last().map_or(cursor, |(id, _)| *id as u64);
    let observations = rows
        .into_iter()
        .map(|(_, o)| lcx_proto::server_api::StoredObservation {
            agent: o.agent,
            seq: o.seq,
            landmarks: o.landmarks,
            tick: o.tick,
        })
        .collect();
    Ok(Json(ObservationPage {
        observations,
        next,
        more,
    }))
}

/// The global complex's Betti numbers, maintained by the writer on every
/// commit: reading them costs the read lock and a copy.
async fn get_homology(State(state): State<AppState>) -> Result<Json<HomologyReport>, AppError> {
    let started = std::time::Instant::now();
    let global = state.global();
    let betti = global.complex.betti().ok_or(AppError::HomologyOff)?;
    let (version, observations) = (global.complex.version(), global.complex.observations());
    drop(global);
    Ok(Json(HomologyReport {
        version,
        observations,
        b0: betti.b0,
        b1: betti.b1,
        b2: betti.b2,
        euler_characteristic: betti.euler_characteristic,
        elapsed_ms: started.elapsed().as_secs_f64() * 1e3,
    }))
}

/// The LCCA baseline's next route for one robot (see [`crate::lcca`]).
async fn lcca_plan(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Body,
) -> Result<Json<lcca::Plan>, AppError> {
    let body = read_body(&headers, body, state.body_timeout()).await?;
    // The same body rules as every JSON route (content type, syntax, fields).
    let request: lcca::PlanRequest = parse_json(&headers, &body)?;
    state.authorize(&headers, request.agent)?;
    let visible = LandmarkComplex::validate_observation(&request.visible)
        .map_err(|e| AppError::BadRequest(e.to_string()))?;
    // The seeds table (bounded, see lcca::MAX_PLANNED_ROBOTS) has its own
    // lock, released before planning; the plan itself holds only the
    // complex's read lock, never the write lock.
    let seeds = {
        let mut table = state.lcca_seeds();
        table.record(request.agent, visible);
        table.as_map()
    };
    let global = state.global();
    Ok(Json(lcca::plan(
        &global.skeleton,
        &global.landmark_observations,
        &seeds,
        request.agent,
    )))
}

/// `ok` (200), or `degraded` (503) while the last write failed: a server
/// that cannot store what it is sent says so to its health checks.
async fn healthz(State(state): State<AppState>) -> impl IntoResponse {
    let (status, word) = if state.writes_failing() {
        (StatusCode::SERVICE_UNAVAILABLE, HEALTH_DEGRADED)
    } else {
        (StatusCode::OK, HEALTH_OK)
    };
    let global = state.global();
    (
        status,
        Json(Health {
            status: word.to_owned(),
            version: global.complex.version(),
            observations: global.complex.observations(),
        }),
    )
}

async fn metrics_page(State(state): State<AppState>) -> impl IntoResponse {
    let page = telemetry::render(&state.global());
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], page)
}
