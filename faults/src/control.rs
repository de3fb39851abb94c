//! The control API: read and change the faults while the proxy runs.
//!
//! - `GET /faults`: `200` with a [`FaultsStatus`] as JSON.
//! - `PUT /faults` with the spec string form as the body (any content
//!   type, e.g. `curl -X PUT --data 'drop-req=0.1,delay=5ms' URL/faults`;
//!   `none` or an empty body clears every fault): `200` with the
//!   [`FaultsStatus`] after the change, or `400` with the parse error as
//!   text, the faults unchanged.
//! - Any other method on `/faults`: `405`; any other path: `404`.

use std::convert::Infallible;
use std::future::Future;
use std::time::Duration;

use bytes::Bytes;
use http_body_util::{BodyExt, Full, Limited};
use hyper::body::Incoming;
use hyper::header::{self, HeaderValue};
use hyper::{Method, Request, Response, StatusCode};
use tokio::net::TcpListener;

use lcx_proto::faults_api::{FaultConfig, FaultsStatus};

use crate::handle::Faults;
use crate::serve::{ProxyError, accept_loop, serve_connection};

/// The largest `PUT /faults` body read.
const MAX_CONTROL_BODY: usize = 4096;

/// How long a `PUT /faults` body may take to arrive.
const CONTROL_BODY_TIMEOUT: Duration = Duration::from_secs(10);

/// Serves the control API for `faults` on `listener` until `shutdown`
/// resolves.
pub async fn serve_control(
    listener: TcpListener,
    faults: Faults,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ProxyError> {
    let addr = listener.local_addr().map_err(ProxyError::LocalAddr)?;
    tracing::info!(%addr, "fault control API started");
    accept_loop(listener, "control", shutdown, move |stream, stopping| {
        let faults = faults.clone();
        let service = hyper::service::service_fn(move |request| answer(request, faults.clone()));
        serve_connection(stream, service, stopping, None)
    })
    .await
}

async fn answer(
    request: Request<Incoming>,
    faults: Faults,
) -> Result<Response<Full<Bytes>>, Infallible> {
    if request.uri().path() != "/faults" {
        return Ok(text(StatusCode::NOT_FOUND, "no such path; try /faults\n"));
    }
    match *request.method() {
        Method::GET => Ok(json(&faults.status())),
        Method::PUT => Ok(put(request.into_body(), &faults).await),
        _ => {
            let mut answer = text(StatusCode::METHOD_NOT_ALLOWED, "/faults takes GET or PUT\n");
            answer
                .headers_mut()
                .insert(header::ALLOW, HeaderValue::from_static("GET, PUT"));
            Ok(answer)
        }
    }
}

async fn put(body: Incoming, faults: &Faults) -> Response<Full<Bytes>> {
    let read = tokio::time::timeout(
        CONTROL_BODY_TIMEOUT,
        Limited::new(body, MAX_CONTROL_BODY).collect(),
    )
    .await;
    let bytes = match read {
        Ok(Ok(collected)) => collected.to_bytes(),
        Ok(Err(_)) => {
            let message = format!("a fault list of at most {MAX_CONTROL_BODY} bytes\n");
            return text(StatusCode::BAD_REQUEST, message);
        }
        Err(_) => return text(StatusCode::REQUEST_TIMEOUT, "body not received in time\n"),
    };
    let Ok(spec) = std::str::from_utf8(&bytes) else {
        return text(StatusCode::BAD_REQUEST, "the fault list is not UTF-8\n");
    };
    let config = match spec.parse::<FaultConfig>() {
        Ok(config) => config,
        Err(error) => return text(StatusCode::BAD_REQUEST, format!("{error}\n")),
    };
    match faults.set(config) {
        Ok(_) => json(&faults.status()),
        Err(error) => text(StatusCode::BAD_REQUEST, format!("{error}\n")),
    }
}

fn json(status: &FaultsStatus) -> Response<Full<Bytes>> {
    let body = serde_json::to_vec(status).expect("a status serializes");
    let mut answer = Response::new(Full::new(Bytes::from(body)));
    answer.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    answer
}

fn text(status: StatusCode, message: impl Into<String>) -> Response<Full<Bytes>> {
    let mut answer = Response::new(Full::new(Bytes::from(message.into())));
    *answer.status_mut() = status;
    answer.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/plain; charset=utf-8"),
    );
    answer
}
