//! The proxy itself: each client request read, decided on, and forwarded
//! (or not) over a pool of upstream connections.

use std::convert::Infallible;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use bytes::{Bytes, BytesMut};
use http_body_util::combinators::BoxBody;
use http_body_util::{BodyExt, Full};
use hyper::body::Incoming;
use hyper::header::{self, HeaderMap, HeaderName, HeaderValue};
use hyper::http::request::Parts;
use hyper::http::uri::{Authority, PathAndQuery};
use hyper::{Request, Response, StatusCode, Uri};
use hyper_util::client::legacy::Client;
use hyper_util::client::legacy::connect::HttpConnector;
use hyper_util::rt::TokioExecutor;
use tokio::net::TcpListener;

use crate::handle::{Count, Faults};
use crate::serve::{Abort, AbortHandle, ProxyError, abort_pair, accept_loop, serve_connection};

/// The largest request body the proxy forwards; a larger one is answered
/// 413 by the proxy itself and never reaches the upstream.
pub const MAX_BODY: usize = 2 * 1024 * 1024;

/// How much of a too-large body is still read (and thrown away) before the
/// 413, so that the client, still sending, reads the answer rather than a
/// reset; past this the proxy answers and closes anyway.
const DRAIN_LIMIT: u64 = 4 * MAX_BODY as u64;

/// How long a client may take to send a request's body.
const BODY_READ_TIMEOUT: Duration = Duration::from_secs(30);

/// How long an answer thrown away (the first of a duplicated request, or a
/// dropped one) is still read, so that its upstream connection goes back to
/// the pool: whole, for an ordinary answer; for an endless stream, this
/// long, then cut.
const DISCARD_READ: Duration = Duration::from_secs(1);

/// Headers that describe one hop (RFC 9110, section 7.6.1), not the
/// message: never passed on in either direction.
const HOP_BY_HOP: [&str; 8] = [
    "connection",
    "keep-alive",
    "proxy-connection",
    "transfer-encoding",
    "te",
    "trailer",
    "upgrade",
    "proxy-authorization",
];

type ProxyBody = BoxBody<Bytes, hyper::Error>;
type Upstream = Client<HttpConnector, Full<Bytes>>;

/// What every request of every connection shares.
struct Shared {
    faults: Faults,
    client: Upstream,
    upstream: Authority,
}

/// Proxies HTTP/1.1 from `listener` to `upstream` with the faults `faults`
/// says, until `shutdown` resolves; then stops accepting and lets open
/// connections finish for a few seconds. Only an accept error that does not
/// pass ends it early.
pub async fn run(
    listener: TcpListener,
    upstream: SocketAddr,
    faults: Faults,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ProxyError> {
    let addr = listener.local_addr().map_err(ProxyError::LocalAddr)?;
    tracing::info!(
        %addr,
        %upstream,
        faults = %faults.config(),
        seed = faults.seed(),
        "fault proxy started"
    );
    let mut connector = HttpConnector::new();
    connector.set_nodelay(true);
    let client = Client::builder(TokioExecutor::new()).build(connector);
    let upstream =
        Authority::try_from(upstream.to_string()).expect("a socket address is a valid authority");
    let shared = Arc::new(Shared {
        faults,
        client,
        upstream,
    });
    accept_loop(listener, "proxy", shutdown, move |stream, stopping| {
        let shared = shared.clone();
        async move {
            let (handle, requested) = abort_pair();
            let handle = Arc::new(handle);
            let service = hyper::service::service_fn(move |request| {
                handle_request(request, shared.clone(), handle.clone())
            });
            serve_connection(stream, service, stopping, Some(requested)).await;
        }
    })
    .await
}

/// One client request, from its arrival to its answer (or its abort).
async fn handle_request(
    request: Request<Incoming>,
    shared: Arc<Shared>,
    connection: Arc<AbortHandle>,
) -> Result<Response<ProxyBody>, Infallible> {
    let faults = &shared.faults;
    let (parts, body) = request.into_parts();
    let body = match read_body(&parts.headers, body).await {
        Ok(body) => body,
        Err(BodyError::TooLarge) => {
            faults.count(Count::Requests);
            faults.count(Count::TooLarge);
            let message = format!("request body over the proxy's limit of {MAX_BODY} bytes\n");
            return Ok(closing(plain(StatusCode::PAYLOAD_TOO_LARGE, message)));
        }
        Err(BodyError::Slow) => {
            let message = format!("request body not received within {BODY_READ_TIMEOUT:?}\n");
            return Ok(closing(plain(StatusCode::REQUEST_TIMEOUT, message)));
        }
        // the client went away mid-body: nobody reads an answer
        Err(BodyError::Read) => return connection.abort(Abort::Close).await,
    };
    faults.count(Count::Requests);
    let decision = faults.decide();
    if decision.reset {
        faults.count(Count::Resets);
        return connection.abort(Abort::Reset).await;
    }
    if decision.drop_req {
        faults.count(Count::DroppedRequests);
        return connection.abort(Abort::Close).await;
    }
    if !decision.delay.is_zero() {
        faults.count(Count::Delayed);
        tokio::time::sleep(decision.delay).await;
    }
    faults.count(Count::Forwarded);
    let mut answer = forward(&shared, &parts, &body).await;
    if decision.duplicate
        && let Ok(first) = answer
    {
        faults.count(Count::Duplicates);
        discard(first.into_body()).await;
        answer = forward(&shared, &parts, &body).await;
    }
    let answer = match answer {
        Ok(answer) => answer,
        Err(error) => {
            faults.count(Count::UpstreamErrors);
            let error = chain(&error);
            tracing::warn!(upstream = %shared.upstream, %error, "upstream gave no answer");
            return Ok(plain(
                StatusCode::BAD_GATEWAY,
                format!("upstream {} gave no answer: {error}\n", shared.upstream),
            ));
        }
    };
    if decision.drop_resp {
        faults.count(Count::DroppedResponses);
        discard(answer.into_body()).await;
        return connection.abort(Abort::Close).await;
    }
    faults.count(Count::Answered);
    let (mut head, body) = answer.into_parts();
    remove_hop_by_hop(&mut head.headers);
    Ok(Response::from_parts(head, body.boxed()))
}

/// Why a request's body was not read.
#[derive(Debug)]
enum BodyError {
    TooLarge,
    /// Not all there within [`BODY_READ_TIMEOUT`].
    Slow,
    /// The client's connection failed mid-body.
    Read,
}

/// The whole body, at most [`MAX_BODY`] bytes (a declared or actual larger
/// one is drained up to [`DRAIN_LIMIT`] and refused); trailers are dropped.
async fn read_body(headers: &HeaderMap, body: Incoming) -> Result<Bytes, BodyError> {
    let declared = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok()?.parse::<u64>().ok());
    if declared.is_some_and(|n| n > DRAIN_LIMIT) {
        return Err(BodyError::TooLarge);
    }
    let too_large = declared.is_some_and(|n| n > MAX_BODY as u64);
    let read = async move {
        let mut body = body;
        let mut kept = BytesMut::new();
        let mut seen = 0_u64;
        while let Some(frame) = body.frame().await {
            let Ok(data) = frame.map_err(|_| BodyError::Read)?.into_data() else {
                continue;
            };
            seen += data.len() as u64;
            if seen > DRAIN_LIMIT {
                break;
            }
            if !too_large && seen <= MAX_BODY as u64 {
                kept.extend_from_slice(&data);
            }
        }
        if too_large || seen > MAX_BODY as u64 {
            Err(BodyError::TooLarge)
        } else {
            Ok(kept.freeze())
        }
    };
    tokio::time::timeout(BODY_READ_TIMEOUT, read)
        .await
        .unwrap_or(Err(BodyError::Slow))
}

/// Sends a copy of the request (its method, path and query, end-to-end
/// headers and body) to the upstream.
async fn forward(
    shared: &Shared,
    parts: &Parts,
    body: &Bytes,
) -> Result<Response<Incoming>, hyper_util::client::legacy::Error> {
    let path = parts
        .uri
        .path_and_query()
        .cloned()
        .unwrap_or_else(|| PathAndQuery::from_static("/"));
    let uri = Uri::builder()
        .scheme("http")
        .authority(shared.upstream.clone())
        .path_and_query(path)
        .build()
        .expect("scheme, authority and path make a URI");
    let mut request = Request::new(Full::new(body.clone()));
    *request.method_mut() = parts.method.clone();
    *request.uri_mut() = uri;
    *request.headers_mut() = parts.headers.clone();
    remove_hop_by_hop(request.headers_mut());
    shared.client.request(request).await
}

/// Reads an answer's body to its end, or for [`DISCARD_READ`], and throws
/// it away.
async fn discard(mut body: Incoming) {
    let _ = tokio::time::timeout(DISCARD_READ, async {
        while let Some(Ok(_)) = body.frame().await {}
    })
    .await;
}

/// Removes the hop-by-hop headers, and those the `Connection` header names.
fn remove_hop_by_hop(headers: &mut HeaderMap) {
    let named: Vec<HeaderName> = headers
        .get_all(header::CONNECTION)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .filter_map(|name| HeaderName::from_bytes(name.trim().as_bytes()).ok())
        .collect();
    for name in named {
        headers.remove(name);
    }
    for name in HOP_BY_HOP {
        headers.remove(name);
    }
}

/// A text answer of the proxy's own.
fn plain(status: StatusCode, text: String) -> Response<ProxyBody> {
    let mut answer = Response::new(Full::new(Bytes::from(text)).map_err(|n| match n {}).boxed());
    *answer.status_mut() = status;
    answer.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/plain; charset=utf-8"),
    );
    answer
}

/// `answer` with `Connection: close`: the rest of what the client sent is
/// not read.
fn closing(mut answer: Response<ProxyBody>) -> Response<ProxyBody> {
    answer
        .headers_mut()
        .insert(header::CONNECTION, HeaderValue::from_static("close"));
    answer
}

/// An error and its sources, `: `-separated (this is the edge that shows it).
fn chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hop_by_hop_headers_and_those_connection_names_are_removed() {
        let mut h = HeaderMap::new();
        h.insert(
            header::CONNECTION,
            HeaderValue::from_static("keep-alive, x-hop"),
        );
        h.insert("x-hop", HeaderValue::from_static("1"));
        h.insert(
            header::TRANSFER_ENCODING,
            HeaderValue::from_static("chunked"),
        );
        h.insert(header::CONTENT_TYPE, HeaderValue::from_static("text/plain"));
        h.insert("x-kept", HeaderValue::from_static("2"));
        remove_hop_by_hop(&mut h);
        let mut left: Vec<&str> = h.keys().map(|k| k.as_str()).collect();
        left.sort();
        assert_eq!(left, ["content-type", "x-kept"]);
    }
}
