//! The sim server's one error type: every refusal becomes a status code and
//! a `{"error": "..."}` body (or, on the act stream, a [`StreamError`]
//! message), never a panic.
//!
//! [`StreamError`]: lcx_proto::sim_api::StreamError

use axum::Json;
use axum::extract::rejection::JsonRejection;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use lcx_proto::sim_api::{ErrorBody, MAX_HOLD_TICKS, MAX_KNOWN_WORDS};

/// Why the sim refused a request.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("name longer than 256 bytes")]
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
    /// An answer that could not be serialised (a bug, never the client's fault).
    #[error("cannot encode the answer")]
    Encode(#[source] serde_json::Error),
}

impl ApiError {
    /// The HTTP status of this refusal (also sent on the act stream).
    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::NameTooLong | ApiError::NotUtf8 => StatusCode::BAD_REQUEST,
            ApiError::WorldFull { .. } | ApiError::WorldDone => StatusCode::CONFLICT,
            ApiError::NonFiniteAction
            | ApiError::BadHold(_)
            | ApiError::BadWakeDistance(_)
            | ApiError::TooManyKnownWords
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
        (self.status(), Json(ErrorBody { error })).into_response()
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
