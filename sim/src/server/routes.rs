//! The router: the handlers, the body limits of the two POST routes and
//! what a connection on a place kept for the agents may ask.

use std::time::Duration;

use axum::body::{Body, Bytes};
use axum::extract::rejection::JsonRejection;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Extension, Json, Router};
use lcx_proto::sim_api::{
    ActRequest, ActResponse, MAX_KNOWN_WORDS, RegisterRequest, RegisterResponse, STREAM_PATH,
};

use super::auth::{Caller, authenticate};
use super::serve::ReservedPlace;
use super::{ApiError, SimServer, stream};

/// Largest `POST /v1/register` body, bytes: a name of at most 256 bytes,
/// each written as a six-byte JSON escape at worst, and `in_turn`.
pub const MAX_REGISTER_BYTES: usize = 4 * 1024;

/// Largest act, bytes (a `POST /v1/act` body or a message on the act
/// stream, in one frame or several): the largest legitimate act is a full
/// `known_landmarks` bitset, [`MAX_KNOWN_WORDS`] words of up to 10 digits
/// and a comma each (721 KB), with the rest of the act.
pub const MAX_ACT_BYTES: usize = 1024 * 1024;

/// The largest legitimate act's `known_landmarks`, written out, plus room
/// for every other field.
const LARGEST_ACT_BYTES: usize = MAX_KNOWN_WORDS * "4294967295,".len() + 1024;
const _: () = assert!(LARGEST_ACT_BYTES <= MAX_ACT_BYTES);
const _: () = assert!(super::agents::MAX_NAME_BYTES * 6 + 64 <= MAX_REGISTER_BYTES);

/// The routes an agent needs: the only ones served on a kept place.
const AGENT_ROUTES: [&str; 3] = ["/v1/register", "/v1/act", STREAM_PATH];

/// The HTTP routes.
pub fn app(state: SimServer) -> Router {
    let body_timeout = state.cfg.limits.body_timeout;
    let bounded = |max| {
        middleware::from_fn_with_state(
            BodyLimit {
                max,
                timeout: body_timeout,
            },
            buffer_body,
        )
    };
    let authenticated = || middleware::from_fn_with_state(state.clone(), authenticate);
    Router::new()
        .route(
            "/v1/register",
            post(register)
                .layer(bounded(MAX_REGISTER_BYTES))
                .layer(authenticated()),
        )
        .route(
            "/v1/act",
            post(act)
                .layer(bounded(MAX_ACT_BYTES))
                .layer(authenticated()),
        )
        .route(STREAM_PATH, get(stream::stream).layer(authenticated()))
        .route("/world", get(world))
        .route("/healthz", get(healthz))
        .fallback(not_found)
        .layer(middleware::from_fn(agents_only_on_kept_places))
        .with_state(state)
}

async fn register(
    State(s): State<SimServer>,
    Extension(caller): Extension<Caller>,
    body: Result<Json<RegisterRequest>, JsonRejection>,
) -> Result<Json<RegisterResponse>, ApiError> {
    let Json(req) = body?;
    Ok(Json(s.register_as(req, caller.0).await?))
}

async fn act(
    State(s): State<SimServer>,
    Extension(caller): Extension<Caller>,
    body: Result<Json<ActRequest>, JsonRejection>,
) -> Result<Json<ActResponse>, ApiError> {
    let Json(req) = body?;
    caller.may_act_for(req.agent)?;
    Ok(Json(s.act(req).await?))
}

/// Ground truth, readable from any origin: the live viewer is a page of the
/// LCX server (another port), and `/world` holds nothing a client could change.
async fn world(State(s): State<SimServer>) -> impl IntoResponse {
    (
        [(header::ACCESS_CONTROL_ALLOW_ORIGIN, "*")],
        Json(s.world_state()),
    )
}

async fn healthz(State(s): State<SimServer>) -> Json<lcx_proto::sim_api::Health> {
    Json(s.health())
}

async fn not_found() -> ApiError {
    ApiError::NotFound
}

/// On a place kept for the agents, only the agents' routes are served;
/// anything else is a 503 `busy` (and the connection closes).
async fn agents_only_on_kept_places(req: Request, next: Next) -> Response {
    if req.extensions().get::<ReservedPlace>().is_some()
        && !AGENT_ROUTES.contains(&req.uri().path())
    {
        return ApiError::Busy.into_response();
    }
    next.run(req).await
}

/// A route's body limits.
#[derive(Clone, Copy)]
struct BodyLimit {
    max: usize,
    timeout: Duration,
}

/// Reads the whole body (at most `max` bytes, within `timeout`) before the
/// handler sees it: an announced oversized body is refused before a byte
/// of it is read (413), a slow one is cut off (408), and a body trickling
/// in costs its own length, not a buffer per read.
async fn buffer_body(State(limit): State<BodyLimit>, req: Request, next: Next) -> Response {
    let (parts, body) = req.into_parts();
    match read_body(&parts.headers, body, limit).await {
        Ok(bytes) => {
            next.run(Request::from_parts(parts, Body::from(bytes)))
                .await
        }
        Err(e) => e.into_response(),
    }
}

async fn read_body(headers: &HeaderMap, body: Body, limit: BodyLimit) -> Result<Bytes, ApiError> {
    use http_body_util::BodyExt;
    let too_large = || ApiError::BodyTooLarge { max: limit.max };
    let announced = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<usize>().ok());
    if announced.is_some_and(|n| n > limit.max) {
        return Err(too_large());
    }
    let mut out = Vec::with_capacity(announced.unwrap_or(0));
    let mut body = body;
    let read = async {
        while let Some(frame) = body.frame().await {
            let frame = frame.map_err(ApiError::BadBody)?;
            if let Some(data) = frame.data_ref() {
                if out.len() + data.len() > limit.max {
                    return Err(too_large());
                }
                out.extend_from_slice(data);
            }
        }
        Ok(())
    };
    match tokio::time::timeout(limit.timeout, read).await {
        Ok(read) => read?,
        Err(_) => return Err(ApiError::BodyTimeout(limit.timeout)),
    }
    Ok(out.into())
}
