//! What the proxy's tests share: a tiny upstream that counts and echoes
//! requests, the proxy and its control API on port 0, a client.

#![allow(dead_code)]

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use axum::Router;
use axum::body::{Body, Bytes};
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{HeaderMap, Method, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use lcx_faults::{Faults, ProxyError};
use tokio::net::TcpListener;
use tokio::sync::{Notify, oneshot};
use tokio::task::JoinHandle;

/// Every test's bound: nothing here should take more than this.
pub const WITHIN: Duration = Duration::from_secs(10);

/// The upstream: `/stream` sends `first\n`, waits for [`Upstream::release`],
/// then sends `second\n`; every other request is answered `201` with its
/// body echoed and `x-echo-method`, `x-echo-uri`, `x-echo-custom` (the
/// request's `x-custom`) headers.
pub struct Upstream {
    pub addr: SocketAddr,
    hits: Arc<AtomicUsize>,
    pub release: Arc<Notify>,
    task: JoinHandle<()>,
}

#[derive(Clone)]
struct UpstreamState {
    hits: Arc<AtomicUsize>,
    release: Arc<Notify>,
}

impl Upstream {
    pub async fn start() -> Self {
        let hits = Arc::new(AtomicUsize::new(0));
        let release = Arc::new(Notify::new());
        let state = UpstreamState {
            hits: hits.clone(),
            release: release.clone(),
        };
        let app = Router::new()
            .route("/stream", get(stream))
            .fallback(echo)
            .layer(DefaultBodyLimit::disable())
            .with_state(state);
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let task = tokio::spawn(async move {
            axum::serve(listener, app).await.unwrap();
        });
        Self {
            addr,
            hits,
            release,
            task,
        }
    }

    /// Requests the upstream received so far.
    pub fn hits(&self) -> usize {
        self.hits.load(Ordering::SeqCst)
    }
}

impl Drop for Upstream {
    fn drop(&mut self) {
        self.task.abort();
    }
}

async fn echo(
    State(state): State<UpstreamState>,
    method: Method,
    uri: Uri,
    headers: HeaderMap,
    body: Bytes,
) -> Response {
    state.hits.fetch_add(1, Ordering::SeqCst);
    let custom = headers
        .get("x-custom")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_owned();
    (
        StatusCode::CREATED,
        [
            ("x-echo-method", method.to_string()),
            ("x-echo-uri", uri.to_string()),
            ("x-echo-custom", custom),
        ],
        body,
    )
        .into_response()
}

async fn stream(State(state): State<UpstreamState>) -> Response {
    state.hits.fetch_add(1, Ordering::SeqCst);
    let chunks = futures_util::stream::unfold(0, move |step| {
        let release = state.release.clone();
        async move {
            match step {
                0 => Some((Ok::<_, std::io::Error>(Bytes::from("first\n")), 1)),
                1 => {
                    release.notified().await;
                    Some((Ok(Bytes::from("second\n")), 2))
                }
                _ => None,
            }
        }
    });
    Response::new(Body::from_stream(chunks))
}

/// The proxy and its control API, in this process, on port 0.
pub struct Proxy {
    pub url: String,
    pub addr: SocketAddr,
    pub control_url: String,
    pub faults: Faults,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<Result<(), ProxyError>>>,
    control_task: JoinHandle<Result<(), ProxyError>>,
}

impl Proxy {
    pub async fn start(upstream: SocketAddr, spec: &str, seed: u64) -> Self {
        let faults = Faults::new(spec.parse().unwrap(), seed).unwrap();
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let control = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let control_url = format!("http://{}", control.local_addr().unwrap());
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(lcx_faults::run(listener, upstream, faults.clone(), async {
            let _ = stopped.await;
        }));
        let control_task = tokio::spawn(lcx_faults::serve_control(
            control,
            faults.clone(),
            std::future::pending(),
        ));
        Self {
            url: format!("http://{addr}"),
            addr,
            control_url,
            faults,
            stop: Some(stop),
            task: Some(task),
            control_task,
        }
    }

    /// Asks the proxy to stop and waits for `run` to return.
    pub async fn stop(&mut self) -> Result<(), ProxyError> {
        let _ = self.stop.take().expect("stopped once").send(());
        let task = self.task.take().expect("stopped once");
        tokio::time::timeout(WITHIN, task)
            .await
            .expect("run returned in time")
            .unwrap()
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        if let Some(task) = &self.task {
            task.abort();
        }
        self.control_task.abort();
    }
}

/// A client with short timeouts that opens a connection per request, so
/// that one request's fault cannot touch the next and no request is
/// retried on a reused connection.
pub fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .no_proxy()
        .timeout(Duration::from_secs(5))
        .connect_timeout(Duration::from_secs(2))
        .pool_max_idle_per_host(0)
        .build()
        .unwrap()
}

/// A client that keeps connections open between requests.
pub fn pooled_client() -> reqwest::Client {
    reqwest::Client::builder()
        .no_proxy()
        .timeout(Duration::from_secs(5))
        .connect_timeout(Duration::from_secs(2))
        .build()
        .unwrap()
}
