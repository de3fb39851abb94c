//! The one error type of the HTTP layer: every failure becomes a status code
//! and a `{"error": "..."}` body, never a panic.

use axum::Json;
use axum::extract::rejection::{JsonRejection, QueryRejection};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use lcx_proto::server_api::{
    CODE_AHEAD_OF_SERVER, CODE_BUSY, CODE_SEQ_CONFLICT, CODE_UNAUTHORIZED, CODE_WRONG_AGENT,
    ErrorBody,
};

/// Errors a handler can answer with.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The request is well-formed JSON but its content is not acceptable.
    #[error("{0}")]
    BadRequest(String),
    /// The body could not be read as the expected JSON (syntax, types,
    /// unknown fields, size, content type); the status comes from axum.
    #[error("{message}")]
    Rejected { status: StatusCode, message: String },
    /// The client's `since` is ahead of this server: its replica came from a
    /// different database. It should resync from version 0.
    #[error("since = {since} is ahead of the server's version {version}; resync from 0")]
    AheadOfServer { since: u64, version: u64 },
    /// A resend of a stored `(agent, seq)` with other landmarks; nothing of
    /// the request was stored.
    #[error(
        "agent {} seq {} was stored with landmarks {:?}; this request sends {:?} under the same seq: a seq names one observation, nothing of this request was stored",
        .0.agent, .0.seq, .0.stored, .0.sent
    )]
    SeqConflict(crate::store::SeqConflict),
    /// A query parameter has a value the route does not take.
    #[error("{0}")]
    BadQuery(String),
    /// The store could not commit; nothing of the request was acknowledged.
    #[error("storage failure, nothing was acknowledged")]
    Storage(#[source] std::sync::Arc<crate::store::StoreError>),
    /// Reading stored observations failed (the database, or the task
    /// reading it).
    #[error("cannot read the stored observations")]
    StoreRead(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// The server is shutting down and takes no new writes.
    #[error("the server is shutting down")]
    ShuttingDown,
    #[error("no such route: {0}")]
    NotFound(String),
    #[error("{path} does not answer {method}")]
    MethodNotAllowed { method: String, path: String },
    /// The server checks tokens and the request has none it knows.
    #[error("{0}")]
    Unauthorized(String),
    /// The token is valid but belongs to another agent.
    #[error(
        "this token belongs to agent {token_agent}, not to agent {agent}: an agent posts only as itself"
    )]
    WrongAgent { token_agent: u64, agent: u64 },
    /// Too many requests of this kind at once; retry later.
    #[error("{0}")]
    Busy(String),
    /// `/complex/homology` on a server started with `--no-homology`.
    #[error("this server keeps no Betti numbers (started with --no-homology)")]
    HomologyOff,
}

impl AppError {
    fn status(&self) -> StatusCode {
        match self {
            AppError::BadRequest(_) => StatusCode::UNPROCESSABLE_ENTITY,
            AppError::Rejected { status, .. } => *status,
            AppError::BadQuery(_) => StatusCode::BAD_REQUEST,
            AppError::AheadOfServer { .. } | AppError::SeqConflict(_) => StatusCode::CONFLICT,
            AppError::Storage(_)
            | AppError::StoreRead(_)
            | AppError::ShuttingDown
            | AppError::Busy(_) => StatusCode::SERVICE_UNAVAILABLE,
            AppError::NotFound(_) | AppError::HomologyOff => StatusCode::NOT_FOUND,
            AppError::MethodNotAllowed { .. } => StatusCode::METHOD_NOT_ALLOWED,
            AppError::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            AppError::WrongAgent { .. } => StatusCode::FORBIDDEN,
        }
    }
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let status = self.status();
        // The answer is this error's edge: its causes are printed here, once.
        let message = lcx_proto::error_text(&self);
        if status.is_server_error() {
            tracing::warn!(error = %message, "request failed");
        } else {
            tracing::debug!(error = %message, %status, "request refused");
        }
        let code = match self {
            AppError::AheadOfServer { .. } => Some(CODE_AHEAD_OF_SERVER.to_owned()),
            AppError::SeqConflict(_) => Some(CODE_SEQ_CONFLICT.to_owned()),
            AppError::Busy(_) => Some(CODE_BUSY.to_owned()),
            AppError::Unauthorized(_) => Some(CODE_UNAUTHORIZED.to_owned()),
            AppError::WrongAgent { .. } => Some(CODE_WRONG_AGENT.to_owned()),
            _ => None,
        };
        (
            status,
            Json(ErrorBody {
                error: message,
                code,
            }),
        )
            .into_response()
    }
}

impl From<crate::ingest::WriteFailure> for AppError {
    fn from(failure: crate::ingest::WriteFailure) -> Self {
        match failure {
            crate::ingest::WriteFailure::Storage(e) => AppError::Storage(e),
            crate::ingest::WriteFailure::Conflict(c) => AppError::SeqConflict(c),
        }
    }
}

impl From<JsonRejection> for AppError {
    fn from(rejection: JsonRejection) -> Self {
        AppError::Rejected {
            status: rejection.status(),
            message: rejection.body_text(),
        }
    }
}

impl From<QueryRejection> for AppError {
    fn from(rejection: QueryRejection) -> Self {
        AppError::Rejected {
            status: rejection.status(),
            message: rejection.body_text(),
        }
    }
}
