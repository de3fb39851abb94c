//! The agent's link to the sim: registration with retries, and acts on a
//! kept-open WebSocket (`GET /v1/stream`, over TCP or the sim's Unix socket)
//! or as one `POST /v1/act` each, retried while the sim hiccups. Every
//! request carries the agent's token once it is known (a sim started with
//! `--tokens` takes nothing without it).

use std::error::Error;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use lcx_proto::agent_api::SimTransport;
use lcx_proto::sim_api::{
    ActRequest, ActResponse, RegisterRequest, RegisterResponse, STREAM_PATH, STREAM_READ_BUFFER,
    StreamError,
};
use serde::Serialize;
use tokio::sync::watch;
use tokio_tungstenite::tungstenite::Error as WsError;

use crate::auth::{SharedToken, with_token};
use crate::backoff::Backoff;
use crate::metrics::AgentMetrics;

/// How long a kept-alive HTTP connection to the sim may sit unused: less
/// than the sim's idle timeout (10 s), so the agent never sends on a
/// connection the sim is closing.
const POOL_IDLE: Duration = Duration::from_secs(5);

/// Why registration failed.
#[derive(Debug, thiserror::Error)]
pub enum RegisterError {
    #[error("the sim at {url} is unreachable after {attempts} attempts")]
    Unreachable {
        url: String,
        attempts: u32,
        /// The last attempt's failure.
        #[source]
        last: SimCallError,
    },
    #[error("the sim at {url} refused to register this agent")]
    Refused {
        url: String,
        #[source]
        reason: SimCallError,
    },
}

/// How an act, retried while the sim fails, ended.
#[derive(Debug)]
pub enum ActOutcome {
    /// The sim's answer.
    Answer(ActResponse),
    /// `stop` turned true while waiting for the sim.
    Stopped,
    /// The sim failed for longer than the give-up time, in a row.
    Lost {
        /// How long the sim failed, seconds.
        secs: f64,
        /// The last failure.
        last: SimCallError,
    },
}

/// Why one request to the sim failed.
#[derive(Debug, thiserror::Error)]
pub enum SimCallError {
    #[error(transparent)]
    Http(#[from] reqwest::Error),
    #[error("sim answered {status}: {body}")]
    Status { status: u16, body: String },
    #[error("cannot encode the act")]
    Encode(#[source] serde_json::Error),
    #[error("cannot connect to the sim's Unix socket {}", path.display())]
    ConnectUnix {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot connect to {addr}")]
    ConnectTcp {
        addr: String,
        #[source]
        source: std::io::Error,
    },
    #[error("not a ws:// URL: {0}")]
    NotWsUrl(String),
    #[error("the act stream's handshake failed")]
    Handshake(#[source] Box<WsError>),
    /// The sim answered the WebSocket upgrade with this HTTP status: it has
    /// no act stream (an older or a different sim).
    #[error("the sim has no act stream (upgrade answered {0})")]
    NoStream(u16),
    #[error("the token cannot be sent in a header")]
    BadToken,
    #[error("cannot send on the act stream")]
    Send(#[source] Box<WsError>),
    #[error("cannot read the act stream")]
    Receive(#[source] Box<WsError>),
    #[error("the sim closed the act stream")]
    Closed,
    #[error("the sim's answer on the act stream is not UTF-8")]
    NotUtf8(#[source] std::str::Utf8Error),
    #[error("unreadable answer on the act stream: {text}")]
    Unreadable {
        /// The answer's first 200 characters.
        text: String,
        #[source]
        source: serde_json::Error,
    },
    #[error("no answer from the sim within {0:?}")]
    Timeout(Duration),
}

/// A TCP or Unix-socket connection under the act stream.
trait StreamIo: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send {}
impl<T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send> StreamIo for T {}

type WsStream = tokio_tungstenite::WebSocketStream<Box<dyn StreamIo>>;

/// The agent's end of the exchange with the sim: registration, then acts
/// on a kept-open WebSocket (TCP or Unix socket) or as HTTP requests.
pub struct SimLink {
    transport: SimTransport,
    client: reqwest::Client,
    /// `{sim}/v1/register`
    register_url: String,
    /// `{sim}/v1/act`
    act_url: String,
    /// `ws://host:port/v1/stream`
    stream_url: String,
    /// Where the stream connects instead of the URL's host and port.
    socket: Option<PathBuf>,
    /// The open stream; dropped on any error and reopened by the next act.
    ws: Option<WsStream>,
    /// The agent's token, sent with every request once set.
    token: SharedToken,
}

impl SimLink {
    /// A link to the sim at base URL `sim`; connects on first use.
    pub fn new(sim: &str, transport: SimTransport, socket: Option<PathBuf>) -> Self {
        let base = sim.trim_end_matches('/');
        // plain ws:// only, like the rest of the loopback/LAN links (no TLS)
        let ws_base = base.strip_prefix("http://").map(|r| format!("ws://{r}"));
        let client = reqwest::Client::builder()
            .pool_idle_timeout(POOL_IDLE)
            .build()
            .unwrap_or_default();
        Self {
            transport,
            client,
            register_url: format!("{base}/v1/register"),
            act_url: format!("{base}/v1/act"),
            stream_url: format!(
                "{}{STREAM_PATH}",
                ws_base.unwrap_or_else(|| base.to_string())
            ),
            socket,
            ws: None,
            token: SharedToken::default(),
        }
    }

    /// Sends `token` (once set) with every request: registration, HTTP
    /// acts and the act stream's upgrade.
    pub fn with_token(mut self, token: SharedToken) -> Self {
        self.token = token;
        self
    }

    /// What error messages name: the stream's URL, or the act URL over HTTP.
    pub fn url(&self) -> &str {
        match self.transport {
            SimTransport::Ws => &self.stream_url,
            SimTransport::Http => &self.act_url,
        }
    }

    /// Registers with the sim: up to `attempts` tries with backoff (100 ms
    /// doubling to 2 s); a 4xx answer ends them at once.
    pub async fn register(
        &mut self,
        name: Option<String>,
        attempts: u32,
        timeout: Duration,
        metrics: &AgentMetrics,
    ) -> Result<RegisterResponse, RegisterError> {
        let url = self.register_url.clone();
        let mut backoff = Backoff::new(Duration::from_millis(100), Duration::from_secs(2));
        let attempts = attempts.max(1);
        // in turn: ignored in realtime; in lockstep the answer comes in id order
        let request = RegisterRequest {
            name,
            in_turn: true,
        };
        let mut attempt = 1;
        loop {
            AgentMetrics::add(&metrics.sim_requests, 1);
            let posted = post_json::<_, RegisterResponse>(
                &self.client,
                (&url, &self.token),
                &request,
                timeout,
            );
            let e = match posted.await {
                Ok(r) => return Ok(r),
                Err(e) => e,
            };
            tracing::warn!(
                attempt,
                attempts,
                error = &e as &dyn Error,
                "registering with the sim failed"
            );
            // a 4xx will not get better
            if matches!(e, SimCallError::Status { status, .. } if (400..500).contains(&status)) {
                return Err(RegisterError::Refused { url, reason: e });
            }
            if attempt == attempts {
                return Err(RegisterError::Unreachable {
                    url,
                    attempts,
                    last: e,
                });
            }
            tokio::time::sleep(backoff.fail()).await;
            attempt += 1;
        }
    }

    /// One act, retried with backoff (50 ms doubling to 2 s) until the sim
    /// answers, `stop` turns true, or the sim has failed for `give_up` in a row.
    pub async fn act_retrying(
        &mut self,
        req: &ActRequest,
        timeout: Duration,
        give_up: Duration,
        stop: &mut watch::Receiver<bool>,
        metrics: &AgentMetrics,
    ) -> ActOutcome {
        let mut backoff = Backoff::new(Duration::from_millis(50), Duration::from_secs(2));
        let failing_since = Instant::now();
        loop {
            AgentMetrics::add(&metrics.sim_requests, 1);
            let r = tokio::select! {
                r = self.act(req, timeout) => r,
                _ = stop.wait_for(|s| *s) => return ActOutcome::Stopped,
            };
            match r {
                Ok(r) => return ActOutcome::Answer(r),
                Err(e) if failing_since.elapsed() > give_up => {
                    return ActOutcome::Lost {
                        secs: failing_since.elapsed().as_secs_f64(),
                        last: e,
                    };
                }
                Err(e) => {
                    tracing::warn!(error = &e as &dyn Error, "act failed; retrying");
                    tokio::time::sleep(backoff.fail()).await;
                }
            }
        }
    }

    /// One act, with `timeout` for the answer.
    pub async fn act(
        &mut self,
        req: &ActRequest,
        timeout: Duration,
    ) -> Result<ActResponse, SimCallError> {
        match self.transport {
            SimTransport::Http => {
                let to = (self.act_url.as_str(), &self.token);
                post_json(&self.client, to, req, timeout).await
            }
            SimTransport::Ws => match tokio::time::timeout(timeout, self.stream_act(req)).await {
                Ok(Ok(r)) => Ok(r),
                Ok(Err(SimCallError::NoStream(status))) => {
                    tracing::warn!(status, url = %self.stream_url, "the sim has no act stream; sending acts as HTTP requests");
                    self.transport = SimTransport::Http;
                    let to = (self.act_url.as_str(), &self.token);
                    post_json(&self.client, to, req, timeout).await
                }
                Ok(Err(e)) => {
                    // a refused request leaves the stream usable; anything else reconnects
                    if !matches!(e, SimCallError::Status { .. }) {
                        self.ws = None;
                    }
                    Err(e)
                }
                Err(_) => {
                    // an answer may still be on its way: never read it as the next one's
                    self.ws = None;
                    Err(SimCallError::Timeout(timeout))
                }
            },
        }
    }

    async fn stream_act(&mut self, req: &ActRequest) -> Result<ActResponse, SimCallError> {
        use futures_util::{SinkExt, StreamExt};
        use tokio_tungstenite::tungstenite::Message;
        let ws = match &mut self.ws {
            Some(ws) => ws,
            None => {
                let stream = connect_stream(&self.stream_url, self.socket.as_deref(), &self.token);
                self.ws.insert(stream.await?)
            }
        };
        let body = serde_json::to_string(req).map_err(SimCallError::Encode)?;
        ws.send(Message::text(body))
            .await
            .map_err(|e| SimCallError::Send(Box::new(e)))?;
        loop {
            let msg = match ws.next().await {
                Some(Ok(m)) => m,
                Some(Err(e)) => return Err(SimCallError::Receive(Box::new(e))),
                None => return Err(SimCallError::Closed),
            };
            let text = match &msg {
                Message::Text(t) => t.as_str(),
                Message::Binary(b) => std::str::from_utf8(b).map_err(SimCallError::NotUtf8)?,
                Message::Close(_) => return Err(SimCallError::Closed),
                _ => continue,
            };
            return match serde_json::from_str::<ActResponse>(text) {
                Ok(r) => Ok(r),
                Err(e) => match serde_json::from_str::<StreamError>(text) {
                    Ok(err) => Err(SimCallError::Status {
                        status: err.status,
                        body: err.error.chars().take(300).collect(),
                    }),
                    Err(_) => Err(SimCallError::Unreadable {
                        text: text.chars().take(200).collect(),
                        source: e,
                    }),
                },
            };
        }
    }
}

async fn connect_stream(
    url: &str,
    socket: Option<&Path>,
    token: &SharedToken,
) -> Result<WsStream, SimCallError> {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let mut request = url
        .into_client_request()
        .map_err(|e| SimCallError::Handshake(Box::new(e)))?;
    if let Some(t) = token.get() {
        let value = reqwest::header::HeaderValue::from_str(&format!("Bearer {t}"))
            .map_err(|_| SimCallError::BadToken)?;
        request
            .headers_mut()
            .insert(reqwest::header::AUTHORIZATION, value);
    }
    let io: Box<dyn StreamIo> =
        match socket {
            Some(path) => Box::new(tokio::net::UnixStream::connect(path).await.map_err(
                |source| SimCallError::ConnectUnix {
                    path: path.to_path_buf(),
                    source,
                },
            )?),
            None => {
                let addr = url
                    .strip_prefix("ws://")
                    .and_then(|r| r.split('/').next())
                    .ok_or_else(|| SimCallError::NotWsUrl(url.to_string()))?;
                let tcp = tokio::net::TcpStream::connect(addr)
                    .await
                    .map_err(|source| SimCallError::ConnectTcp {
                        addr: addr.to_string(),
                        source,
                    })?;
                // one small message each way per tick: no Nagle delay
                let _ = tcp.set_nodelay(true);
                Box::new(tcp)
            }
        };
    let config = tokio_tungstenite::tungstenite::protocol::WebSocketConfig::default()
        .read_buffer_size(STREAM_READ_BUFFER);
    let (ws, _) = tokio_tungstenite::client_async_with_config(request, io, Some(config))
        .await
        .map_err(|e| match e {
            // a refused token: the stream is there, this agent may not use it
            WsError::Http(resp) if matches!(resp.status().as_u16(), 401 | 403) => {
                SimCallError::Status {
                    status: resp.status().as_u16(),
                    body: String::from_utf8_lossy(resp.body().as_deref().unwrap_or_default())
                        .chars()
                        .take(300)
                        .collect(),
                }
            }
            WsError::Http(resp) => SimCallError::NoStream(resp.status().as_u16()),
            e => SimCallError::Handshake(Box::new(e)),
        })?;
    Ok(ws)
}

/// Posts `body` to `url` with the token (once set) and reads the JSON answer.
async fn post_json<B: Serialize, R: serde::de::DeserializeOwned>(
    client: &reqwest::Client,
    (url, token): (&str, &SharedToken),
    body: &B,
    timeout: Duration,
) -> Result<R, SimCallError> {
    let request = client.post(url).timeout(timeout).json(body);
    let resp = with_token(request, token).send().await?;
    let status = resp.status();
    if !status.is_success() {
        let body = resp.text().await.unwrap_or_default();
        return Err(SimCallError::Status {
            status: status.as_u16(),
            body: body.chars().take(300).collect(),
        });
    }
    Ok(resp.json::<R>().await?)
}
