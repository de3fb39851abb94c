//! The sim server's one error type: every refusal becomes a status code and
//! a `{"error": "..."}` body (or, on the act stream, a [`StreamError`]
//! message), never a panic.
//!
//! [`StreamError`]: lcx_proto::sim_api::StreamError

use std::time::Duration;

use axum::Json;
use axum::extract::rejection::JsonRejection;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use lcx_proto::sim_api::{
    ErrorBody, MAX_HOLD_TICKS, MAX_KNOWN_WORDS, MAX_RADIO_MESSAGE_BYTES, MAX_RADIO_MESSAGES,
};
use lcx_proto::team::TeamError;

use super::agents::MAX_NAME_BYTES;

/// Why the sim refused a request.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("name longer than {MAX_NAME_BYTES} bytes")]
    NameTooLong,
    #[error("the world is full ({max} agents)")]
    WorldFull { max: usize },
    #[error("the world is done")]
    WorldDone,
    #[error("action values must be finite")]
    NonFiniteAction,
    #[error("hold must be 1..={MAX_HOLD_TICKS} ticks, got {0}")]
    BadHold(u32),
    #[error("wake.obstacle_within_m must be a finite distance >= 0, got {0}")]
    BadWakeDistance(f32),
    #[error("known_landmarks has more than {MAX_KNOWN_WORDS} words")]
    TooManyKnownWords,
    #[error("no agent {0}")]
    NoAgent(u32),
    #[error("radio messages need a world served with --comms radio")]
    RadioOff,
    #[error("an act carries at most {MAX_RADIO_MESSAGES} radio messages, got {0}")]
    TooManyRadioMessages(usize),
    #[error("radio message {index} is longer than {MAX_RADIO_MESSAGE_BYTES} bytes of JSON")]
    RadioMessageTooLarge { index: usize },
    #[error("radio message {index}")]
    BadRadioMessage {
        index: usize,
        #[source]
        source: TeamError,
    },
    /// A binary message on the act stream that is not UTF-8.
    #[error("act messages are UTF-8 JSON")]
    NotUtf8,
    /// A message on the act stream that is not an act request.
    #[error("bad act request")]
    BadActRequest(#[source] serde_json::Error),
    /// The body could not be read as the expected JSON; status from axum.
    #[error("{message}")]
    Rejected { status: StatusCode, message: String },
    #[error("no such endpoint")]
    NotFound,
    /// No token, or one the sim does not know, where the sim takes tokens.
    #[error(
        "{0}: this sim takes registrations and acts only with `Authorization: Bearer <token>`, the agent's own token"
    )]
    Unauthorized(String),
    /// A token of one agent on an act for another.
    #[error(
        "the token is agent {token_agent}'s: it acts for no other agent (this act is for agent {agent})"
    )]
    WrongAgent { token_agent: u64, agent: u32 },
    /// A token whose agent id has no place in this world.
    #[error("the token is agent {agent}'s, and this world has places for agents 0 to {} only", max.saturating_sub(1))]
    OutsideWorld { agent: u64, max: usize },
    #[error("a request body on this route holds at most {max} bytes")]
    BodyTooLarge { max: usize },
    #[error("the request body did not arrive within {} s", .0.as_secs_f64())]
    BodyTimeout(Duration),
    #[error("cannot read the request body")]
    BadBody(#[source] axum::Error),
    /// A request on a connection place kept for the agents that is not
    /// one of the agents' routes.
    #[error("too many open connections; retry later")]
    Busy,
    /// An answer that could not be serialised (a bug, never the client's fault).
    #[error("cannot encode the answer")]
    Encode(#[source] serde_json::Error),
}

impl ApiError {
    /// The HTTP status of this refusal (also sent on the act stream).
    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::NameTooLong | ApiError::NotUtf8 | ApiError::BadBody(_) => {
                StatusCode::BAD_REQUEST
            }
            ApiError::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            ApiError::WrongAgent { .. } | ApiError::OutsideWorld { .. } => StatusCode::FORBIDDEN,
            ApiError::BodyTooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::BodyTimeout(_) => StatusCode::REQUEST_TIMEOUT,
            ApiError::Busy => StatusCode::SERVICE_UNAVAILABLE,
            ApiError::WorldFull { .. } | ApiError::WorldDone => StatusCode::CONFLICT,
            ApiError::NonFiniteAction
            | ApiError::BadHold(_)
            | ApiError::BadWakeDistance(_)
            | ApiError::TooManyKnownWords
            | ApiError::RadioOff
            | ApiError::TooManyRadioMessages(_)
            | ApiError::RadioMessageTooLarge { .. }
            | ApiError::BadRadioMessage { .. }
            | ApiError::BadActRequest(_) => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::Rejected { status, .. } => *status,
            ApiError::NoAgent(_) | ApiError::NotFound => StatusCode::NOT_FOUND,
            ApiError::Encode(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The text a client sees: this error and its causes, each once.
    pub fn message(&self) -> String {
        lcx_proto::error_text(self)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let error = self.message();
        let mut response = (self.status(), Json(ErrorBody { error })).into_response();
        let headers = response.headers_mut();
        match self {
            ApiError::Unauthorized(_) => {
                headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            }
            // the rest of the body (or the next request) is not waited for
            ApiError::BodyTooLarge { .. }
            | ApiError::BodyTimeout(_)
            | ApiError::BadBody(_)
            | ApiError::Busy => {
                headers.insert(header::CONNECTION, HeaderValue::from_static("close"));
            }
            _ => {}
        }
        response
    }
}

impl From<JsonRejection> for ApiError {
    fn from(r: JsonRejection) -> Self {
        ApiError::Rejected {
            status: r.status(),
            message: r.body_text(),
        }
    }
}
