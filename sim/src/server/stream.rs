//! The act stream (`GET /v1/stream`): one agent's acts on a kept-open
//! WebSocket, answered one at a time, in order. The token is checked at the
//! upgrade (a 401 instead of a stream); each act must be for the token's
//! agent (else a 403 message, and the stream stays open).

use axum::Extension;
use axum::extract::State;
use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::response::Response;
use lcx_proto::sim_api::{ActRequest, STREAM_READ_BUFFER, StreamError};

use super::auth::Caller;
use super::routes::MAX_ACT_BYTES;
use super::{ApiError, SimServer};

pub(super) async fn stream(
    State(s): State<SimServer>,
    Extension(caller): Extension<Caller>,
    ws: WebSocketUpgrade,
) -> Response {
    // Messages are a few KiB; the 128 KiB default read buffer is zeroed
    // before every read, which cost more than the rest of the exchange.
    ws.read_buffer_size(STREAM_READ_BUFFER)
        .max_message_size(MAX_ACT_BYTES)
        .max_frame_size(MAX_ACT_BYTES)
        .on_upgrade(move |socket| serve_stream(s, caller, socket))
}

/// The next act message's text: `Ok(None)` when the stream ends (closed,
/// broken, over the size limit, or silent past the head timeout), `Err`
/// for a message to refuse.
async fn next_act(s: &SimServer, socket: &mut WebSocket) -> Result<Option<Utf8Bytes>, ApiError> {
    let idle = s.cfg.limits.head_timeout;
    loop {
        let msg = match tokio::time::timeout(idle, socket.recv()).await {
            Ok(Some(Ok(msg))) => msg,
            Ok(Some(Err(e))) => {
                tracing::debug!(error = %e, "act stream ended with an error");
                return Ok(None);
            }
            Ok(None) => return Ok(None),
            Err(_) => {
                tracing::debug!(
                    secs = idle.as_secs_f64(),
                    "no act on the stream within the head timeout: closed"
                );
                return Ok(None);
            }
        };
        return match msg {
            Message::Text(t) => Ok(Some(t)),
            Message::Binary(b) => String::from_utf8(b.to_vec())
                .map(|t| Some(t.into()))
                .map_err(|_| ApiError::NotUtf8),
            Message::Close(_) => Ok(None),
            // pings are answered by the WebSocket layer
            Message::Ping(_) | Message::Pong(_) => continue,
        };
    }
}

/// One agent's act stream: requests are answered one at a time, in order.
async fn serve_stream(s: SimServer, caller: Caller, mut socket: WebSocket) {
    loop {
        let reply = match next_act(&s, &mut socket).await {
            Ok(None) => return,
            Ok(Some(text)) => match serde_json::from_str::<ActRequest>(text.as_str()) {
                Ok(req) => match caller.may_act_for(req.agent) {
                    Ok(()) => s.act(req).await,
                    Err(e) => Err(e),
                },
                Err(e) => Err(ApiError::BadActRequest(e)),
            },
            Err(e) => Err(e),
        };
        let sent = match reply {
            Ok(resp) => match serde_json::to_string(&resp) {
                Ok(body) => socket.send(Message::Text(body.into())).await,
                Err(e) => send_stream_error(&mut socket, ApiError::Encode(e)).await,
            },
            Err(e) => send_stream_error(&mut socket, e).await,
        };
        if sent.is_err() {
            return;
        }
    }
}

async fn send_stream_error(socket: &mut WebSocket, error: ApiError) -> Result<(), axum::Error> {
    let body = serde_json::to_string(&StreamError {
        status: error.status().as_u16(),
        error: error.message(),
    })
    .unwrap_or_default();
    socket.send(Message::Text(body.into())).await
}
