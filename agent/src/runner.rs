//! The robot's loop: register with the sim, then scan -> encode -> policy ->
//! act, pushing observations into the outbox that the uplink task flushes.

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

use lcx_proto::sensor::{OBS_LEN, Scan, encode_into};
use lcx_proto::sim_api::{
    ActRequest, ActResponse, MAX_HOLD_TICKS, RegisterRequest, RegisterResponse, STREAM_PATH,
    STREAM_READ_BUFFER, StreamError,
};
use serde::Serialize;
use tokio::sync::watch;

use crate::metrics::{AgentMetrics, MetricsSnapshot};
use crate::outbox::{Backoff, Outbox, PushOutcome, Uplink, UplinkConfig};
use crate::policy::{ActionMask, Policy, PolicyError, Sensed};

/// Settings of one robot run.
#[derive(Clone, Debug)]
pub struct RunConfig {
    /// Sim base URL.
    pub sim: String,
    /// Server base URL.
    pub server: String,
    /// Label sent to the sim.
    pub name: Option<String>,
    /// The agent id used with the server (default: the id the sim gives out).
    pub agent_id: Option<u64>,
    /// Stop after this many decisions.
    pub max_decisions: Option<u64>,
    /// Registration attempts before giving up (with backoff between them).
    pub register_attempts: u32,
    /// Timeout of one sim request (lockstep acts wait for the other agents).
    pub sim_timeout: Duration,
    /// How long the sim may fail in a row mid-run before the agent gives up
    /// (exit non-zero, after a final flush and the summary line).
    pub sim_give_up: Duration,
    /// Timeout of one server request.
    pub server_timeout: Duration,
    /// Deadline of the last flush on exit.
    pub final_flush: Duration,
    /// Interval of the periodic metrics log line.
    pub log_every: Duration,
    /// Append every queued observation here as a JSON line
    /// `{"agent":A,"seq":S,"landmarks":[...]}` (for cross-process checks).
    pub observations_log: Option<PathBuf>,
    /// Write the replica here on exit: `{"agent":A,"version":V,"simplices":[[...],...]}`.
    pub replica_out: Option<PathBuf>,
    /// Send a policy's hold hints to the sim (one request per open-loop leg);
    /// false decides at every tick (`--no-hold`).
    pub holds: bool,
    /// How acts travel to the sim: one kept-open WebSocket (the default) or
    /// one HTTP request each.
    pub sim_transport: SimTransport,
    /// Open the act stream on this Unix socket of the sim (`lcx-sim serve
    /// --socket`) instead of its TCP port: same messages, less kernel time
    /// per tick. Registration and HTTP acts still use `sim`.
    pub sim_socket: Option<std::path::PathBuf>,
}

/// How the agent sends its acts to the sim.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SimTransport {
    /// `GET /v1/stream`, a WebSocket kept open for the run: no HTTP request
    /// per tick (about half the CPU of a lockstep tick went to HTTP).
    Ws,
    /// `POST /v1/act`, one request per act.
    Http,
}

impl RunConfig {
    pub fn new(sim: impl Into<String>, server: impl Into<String>) -> Self {
        Self {
            sim: sim.into().trim_end_matches('/').to_string(),
            server: server.into().trim_end_matches('/').to_string(),
            name: None,
            agent_id: None,
            max_decisions: None,
            register_attempts: 10,
            sim_timeout: Duration::from_secs(10),
            sim_give_up: Duration::from_secs(30),
            server_timeout: Duration::from_secs(2),
            final_flush: Duration::from_secs(5),
            log_every: Duration::from_secs(10),
            observations_log: None,
            replica_out: None,
            holds: true,
            sim_transport: SimTransport::Ws,
            sim_socket: None,
        }
    }
}

/// Why a run ended with an error.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("the sim at {url} is unreachable after {attempts} attempts: {last}")]
    SimUnreachable {
        url: String,
        attempts: u32,
        last: String,
    },
    #[error("the sim at {url} refused to register this agent: {reason}")]
    SimRefused { url: String, reason: String },
    #[error("the sim at {url} failed for {secs:.0} s in a row: {last}")]
    SimLost {
        url: String,
        secs: f64,
        last: String,
        summary: Box<RunSummary>,
    },
    #[error("policy failed: {0}")]
    Policy(#[from] PolicyError),
    #[error("cannot write {}: {source}", path.display())]
    Output {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Why a run stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    MaxDecisions,
    SimDone,
    Shutdown,
    /// The sim failed for `sim_give_up` in a row (the run is an error).
    SimLost,
}

/// What a finished run reports (printed as one JSON line by `lcx-agent`).
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    pub event: &'static str,
    pub stop: StopReason,
    /// Observations still unacknowledged after the final flush.
    pub unacked_at_exit: usize,
    pub wall_s: f64,
    pub decisions_per_s: f64,
    #[serde(flatten)]
    pub metrics: MetricsSnapshot,
    /// Replica simplex counts per dimension at exit.
    pub replica_counts: [u64; 3],
    /// Policy-specific counters (LCCA: segments, navigation segments, plans, ...).
    #[serde(skip_serializing_if = "serde_json::Value::is_null")]
    pub policy_stats: serde_json::Value,
}

/// An error with its chain of causes, `a: b: c`.
pub(crate) fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let t = c.to_string();
        if !s.contains(&t) {
            s.push_str(": ");
            s.push_str(&t);
        }
        cur = c.source();
    }
    s
}

#[derive(Debug, thiserror::Error)]
enum SimCallError {
    #[error("{}", chain(.0))]
    Http(#[from] reqwest::Error),
    #[error("sim answered {status}: {body}")]
    Status { status: u16, body: String },
    #[error("act stream: {0}")]
    Stream(String),
    /// The sim answered the WebSocket upgrade with this HTTP status: it has
    /// no act stream (an older or a different sim).
    #[error("the sim has no act stream (upgrade answered {0})")]
    NoStream(u16),
    #[error("no answer from the sim within {0:?}")]
    Timeout(Duration),
}

/// A TCP or Unix-socket connection under the act stream.
trait StreamIo: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send {}
impl<T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send> StreamIo for T {}

type WsStream = tokio_tungstenite::WebSocketStream<Box<dyn StreamIo>>;

/// The agent's end of the act exchange with the sim.
struct SimLink {
    transport: SimTransport,
    client: reqwest::Client,
    /// `{sim}/v1/act`
    act_url: String,
    /// `ws://host:port/v1/stream`
    stream_url: String,
    /// Where the stream connects instead of the URL's host and port.
    socket: Option<std::path::PathBuf>,
    /// The open stream; dropped on any error and reopened by the next act.
    ws: Option<WsStream>,
}

impl SimLink {
    fn new(
        sim: &str,
        transport: SimTransport,
        socket: Option<std::path::PathBuf>,
        client: reqwest::Client,
    ) -> Self {
        let base = sim.trim_end_matches('/');
        // plain ws:// only, like the rest of the loopback/LAN links (no TLS)
        let ws_base = base.strip_prefix("http://").map(|r| format!("ws://{r}"));
        Self {
            transport,
            client,
            act_url: format!("{base}/v1/act"),
            stream_url: format!(
                "{}{STREAM_PATH}",
                ws_base.unwrap_or_else(|| base.to_string())
            ),
            socket,
            ws: None,
        }
    }

    /// What error messages name.
    fn url(&self) -> &str {
        match self.transport {
            SimTransport::Ws => &self.stream_url,
            SimTransport::Http => &self.act_url,
        }
    }

    async fn act(
        &mut self,
        req: &ActRequest,
        timeout: Duration,
    ) -> Result<ActResponse, SimCallError> {
        match self.transport {
            SimTransport::Http => post_json(&self.client, &self.act_url, req, timeout).await,
            SimTransport::Ws => match tokio::time::timeout(timeout, self.stream_act(req)).await {
                Ok(Ok(r)) => Ok(r),
                Ok(Err(SimCallError::NoStream(status))) => {
                    tracing::warn!(status, url = %self.stream_url, "the sim has no act stream; sending acts as HTTP requests");
                    self.transport = SimTransport::Http;
                    post_json(&self.client, &self.act_url, req, timeout).await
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
            None => self
                .ws
                .insert(connect_stream(&self.stream_url, self.socket.as_deref()).await?),
        };
        let body = serde_json::to_string(req).map_err(|e| SimCallError::Stream(e.to_string()))?;
        ws.send(Message::text(body))
            .await
            .map_err(|e| SimCallError::Stream(chain(&e)))?;
        loop {
            let msg = match ws.next().await {
                Some(Ok(m)) => m,
                Some(Err(e)) => return Err(SimCallError::Stream(chain(&e))),
                None => return Err(SimCallError::Stream("the sim closed the stream".into())),
            };
            let text = match &msg {
                Message::Text(t) => t.as_str(),
                Message::Binary(b) => {
                    std::str::from_utf8(b).map_err(|e| SimCallError::Stream(e.to_string()))?
                }
                Message::Close(_) => {
                    return Err(SimCallError::Stream("the sim closed the stream".into()));
                }
                _ => continue,
            };
            return match serde_json::from_str::<ActResponse>(text) {
                Ok(r) => Ok(r),
                Err(e) => match serde_json::from_str::<StreamError>(text) {
                    Ok(err) => Err(SimCallError::Status {
                        status: err.status,
                        body: err.error.chars().take(300).collect(),
                    }),
                    Err(_) => Err(SimCallError::Stream(format!(
                        "unreadable answer ({e}): {}",
                        text.chars().take(200).collect::<String>()
                    ))),
                },
            };
        }
    }
}

async fn connect_stream(
    url: &str,
    socket: Option<&std::path::Path>,
) -> Result<WsStream, SimCallError> {
    let io: Box<dyn StreamIo> = match socket {
        Some(path) => Box::new(tokio::net::UnixStream::connect(path).await.map_err(|e| {
            SimCallError::Stream(format!(
                "connecting to the sim's Unix socket {}: {e}",
                path.display()
            ))
        })?),
        None => {
            let addr = url
                .strip_prefix("ws://")
                .and_then(|r| r.split('/').next())
                .ok_or_else(|| SimCallError::Stream(format!("not a ws:// URL: {url}")))?;
            let tcp = tokio::net::TcpStream::connect(addr)
                .await
                .map_err(|e| SimCallError::Stream(format!("connecting to {addr}: {e}")))?;
            // one small message each way per tick: no Nagle delay
            let _ = tcp.set_nodelay(true);
            Box::new(tcp)
        }
    };
    let config = tokio_tungstenite::tungstenite::protocol::WebSocketConfig::default()
        .read_buffer_size(STREAM_READ_BUFFER);
    let (ws, _) = tokio_tungstenite::client_async_with_config(url, io, Some(config))
        .await
        .map_err(|e| match e {
            tokio_tungstenite::tungstenite::Error::Http(resp) => {
                SimCallError::NoStream(resp.status().as_u16())
            }
            e => SimCallError::Stream(chain(&e)),
        })?;
    Ok(ws)
}

async fn post_json<B: Serialize, R: serde::de::DeserializeOwned>(
    client: &reqwest::Client,
    url: &str,
    body: &B,
    timeout: Duration,
) -> Result<R, SimCallError> {
    let resp = client.post(url).timeout(timeout).json(body).send().await?;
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

/// Registers with the sim, retrying with backoff.
async fn register(
    client: &reqwest::Client,
    config: &RunConfig,
    metrics: &AgentMetrics,
) -> Result<RegisterResponse, RunError> {
    let url = format!("{}/v1/register", config.sim);
    let mut backoff = Backoff::new(Duration::from_millis(100), Duration::from_secs(2));
    let attempts = config.register_attempts.max(1);
    let mut last = String::new();
    for attempt in 1..=attempts {
        AgentMetrics::add(&metrics.sim_requests, 1);
        match post_json::<_, RegisterResponse>(
            client,
            &url,
            &RegisterRequest {
                name: config.name.clone(),
            },
            config.sim_timeout,
        )
        .await
        {
            Ok(r) => return Ok(r),
            Err(e) => {
                last = e.to_string();
                tracing::warn!(attempt, attempts, error = %last, "registering with the sim failed");
                // a 4xx will not get better
                if matches!(e, SimCallError::Status { status, .. } if (400..500).contains(&status))
                {
                    return Err(RunError::SimRefused { url, reason: last });
                }
                if attempt < attempts {
                    tokio::time::sleep(backoff.fail()).await;
                }
            }
        }
    }
    Err(RunError::SimUnreachable {
        url,
        attempts,
        last,
    })
}

/// Runs one robot until `max_decisions`, the sim's `done`, or `stop` turns true.
pub async fn run(
    config: RunConfig,
    mut policy: Box<dyn Policy>,
    metrics: Arc<AgentMetrics>,
    mut stop: watch::Receiver<bool>,
) -> Result<RunSummary, RunError> {
    let client = reqwest::Client::new();
    let reg = tokio::select! {
        r = register(&client, &config, &metrics) => r?,
        _ = stop.wait_for(|s| *s) => {
            return Ok(summary(StopReason::Shutdown, 0, Instant::now(), &metrics, policy.as_ref(), [0; 3]));
        }
    };
    let agent = config.agent_id.unwrap_or(u64::from(reg.agent));
    metrics.agent.store(agent, Relaxed);
    policy.on_registered(agent, reg.decision_steps as f32 * reg.dt);
    tracing::info!(agent, sim_agent = reg.agent, tick = reg.tick, clock = %reg.clock, start = ?reg.start, policy = policy.name(), "registered with the sim");

    let mut uplink_cfg = UplinkConfig::new(config.server.clone());
    uplink_cfg.request_timeout = config.server_timeout;
    let mut obs_log = match &config.observations_log {
        Some(path) => Some(std::io::BufWriter::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(|source| RunError::Output {
                    path: path.clone(),
                    source,
                })?,
        )),
        None => None,
    };
    let mut uplink = Uplink::start(Outbox::new(agent), uplink_cfg, metrics.clone());

    let mut link = SimLink::new(
        &config.sim,
        config.sim_transport,
        config.sim_socket.clone(),
        client.clone(),
    );
    let mut scan: Scan = reg.scan;
    let period_s = reg.decision_steps as f32 * reg.dt;
    // ticks since the previous decision (0 before the first)
    let mut tick = reg.tick;
    let mut elapsed = 0u32;
    let mut obs = Box::new([0.0f32; OBS_LEN]);
    let started = Instant::now();
    let mut last_log = Instant::now();
    let mut decisions = 0u64;
    let stop_reason;
    loop {
        if *stop.borrow() {
            stop_reason = StopReason::Shutdown;
            break;
        }
        if config.max_decisions.is_some_and(|n| decisions >= n) {
            stop_reason = StopReason::MaxDecisions;
            break;
        }
        let t0 = Instant::now();
        let (undetected_in_sight, full) = uplink.with_outbox(|ob| {
            encode_into(&scan, |id| ob.is_detected(id), &mut obs[..]);
            let n = scan
                .landmarks
                .iter()
                .filter(|l| l.in_sight && !ob.is_detected(l.id))
                .count();
            (n, ob.is_full())
        });
        let mask = ActionMask {
            observe_allowed: !full,
        };
        let sensed = Sensed {
            obs: &obs,
            scan: &scan,
            undetected_in_sight,
            elapsed,
        };
        let ti = Instant::now();
        let action = match policy.decide(&sensed, mask) {
            Ok(a) => a,
            Err(e) => {
                let unacked = uplink.shutdown_keep(config.final_flush).await;
                tracing::error!(error = %e, unacked, "the policy failed; stopping after a final flush");
                return Err(RunError::Policy(e));
            }
        };
        metrics.record_inference(ti.elapsed());
        decisions += 1;
        AgentMetrics::add(&metrics.decisions, 1);
        if action.observe {
            AgentMetrics::add(&metrics.observe_decisions, 1);
            let ids = scan.visible_ids();
            if let PushOutcome::Queued(seq) = uplink.push(&ids) {
                tracing::trace!(seq, "observation queued");
                if let Some(w) = obs_log.as_mut() {
                    let line = serde_json::json!({"agent": agent, "seq": seq, "landmarks": ids});
                    if let Err(e) = writeln!(w, "{line}") {
                        tracing::warn!(error = %e, "cannot write the observations log; not logging further");
                        obs_log = None;
                    }
                }
            }
        }
        metrics.record_decision(t0.elapsed());

        // act, retrying while the sim hiccups
        let mut req = ActRequest::new(reg.agent, action.command());
        if config.holds && action.hold > 1 {
            req.hold = action.hold.min(MAX_HOLD_TICKS);
            req.wake = action.wake;
            if req.wake.landmark_enters_range {
                // only landmarks new to this robot should end the hold
                req.known_landmarks = uplink.with_outbox(|ob| ob.detected_bitset());
            }
        }
        // a realtime hold takes its length in world time
        let sim_timeout = config.sim_timeout + Duration::from_secs_f32(period_s * req.hold as f32);
        let mut backoff = Backoff::new(Duration::from_millis(50), Duration::from_secs(2));
        let failing_since = Instant::now();
        let resp: ActResponse = loop {
            AgentMetrics::add(&metrics.sim_requests, 1);
            let r = tokio::select! {
                r = link.act(&req, sim_timeout) => r,
                _ = stop.wait_for(|s| *s) => break None,
            };
            match r {
                Ok(r) => break Some(r),
                Err(e) => {
                    if failing_since.elapsed() > config.sim_give_up {
                        let replica_counts = uplink.with_outbox(|ob| ob.replica().counts());
                        let unacked = uplink.shutdown(config.final_flush).await;
                        tracing::error!(unacked, "giving up on the sim");
                        let summary = Box::new(summary(
                            StopReason::SimLost,
                            unacked,
                            started,
                            &metrics,
                            policy.as_ref(),
                            replica_counts,
                        ));
                        return Err(RunError::SimLost {
                            url: link.url().to_string(),
                            secs: failing_since.elapsed().as_secs_f64(),
                            last: e.to_string(),
                            summary,
                        });
                    }
                    tracing::warn!(error = %e, "act failed; retrying");
                    tokio::time::sleep(backoff.fail()).await;
                }
            }
        }
        .unwrap_or_else(|| ActResponse {
            tick: 0,
            scan: Scan::default(),
            collisions: vec![],
            done: false,
        });
        if *stop.borrow() {
            stop_reason = StopReason::Shutdown;
            break;
        }
        AgentMetrics::add(&metrics.collisions, resp.collisions.len() as u64);
        elapsed = u32::try_from(resp.tick.saturating_sub(tick)).unwrap_or(u32::MAX);
        tick = resp.tick;
        AgentMetrics::add(&metrics.ticks, u64::from(elapsed));
        scan = resp.scan;
        if resp.done {
            stop_reason = StopReason::SimDone;
            break;
        }
        if last_log.elapsed() >= config.log_every {
            last_log = Instant::now();
            let s = metrics.snapshot(policy.name());
            tracing::info!(
                agent,
                decisions = s.decisions,
                observations = s.observations,
                acked = s.observations_acked,
                pending = s.observations_pending,
                requests = s.requests,
                retries = s.retries,
                bytes_up = s.bytes_up,
                bytes_down = s.bytes_down,
                inference_p50_us = s.inference.p50_us,
                inference_p99_us = s.inference.p99_us,
                replica_version = s.replica_version,
                "agent metrics"
            );
        }
    }
    let unacked = uplink.shutdown_keep(config.final_flush).await;
    if let Some(mut w) = obs_log.take() {
        let _ = w.flush();
    }
    let replica_counts = uplink.with_outbox(|ob| ob.replica().counts());
    if let Some(path) = &config.replica_out {
        let body = uplink.with_outbox(|ob| {
            let r = ob.replica();
            serde_json::json!({"agent": agent, "version": r.version(), "simplices": r.simplices().iter().map(|s| s.ids()).collect::<Vec<_>>()})
        });
        std::fs::write(path, body.to_string()).map_err(|source| RunError::Output {
            path: path.clone(),
            source,
        })?;
    }
    if unacked > 0 {
        tracing::warn!(
            unacked,
            "observations left unacknowledged at exit (server unreachable)"
        );
    }
    Ok(summary(
        stop_reason,
        unacked,
        started,
        &metrics,
        policy.as_ref(),
        replica_counts,
    ))
}

fn summary(
    stop: StopReason,
    unacked: usize,
    started: Instant,
    metrics: &AgentMetrics,
    policy: &dyn Policy,
    replica_counts: [u64; 3],
) -> RunSummary {
    let wall = started.elapsed().as_secs_f64();
    let m = metrics.snapshot(policy.name());
    RunSummary {
        event: "agent_summary",
        stop,
        unacked_at_exit: unacked,
        wall_s: wall,
        decisions_per_s: if wall > 0.0 {
            m.decisions as f64 / wall
        } else {
            0.0
        },
        metrics: m,
        replica_counts,
        policy_stats: policy.stats(),
    }
}

/// Serves `GET /metrics` (Prometheus text) until `stop` turns true.
pub async fn serve_metrics(
    listener: tokio::net::TcpListener,
    metrics: Arc<AgentMetrics>,
    policy: String,
    mut stop: watch::Receiver<bool>,
) -> std::io::Result<()> {
    use axum::routing::get;
    let app = axum::Router::new().route(
        "/metrics",
        get(move || {
            let m = metrics.clone();
            let p = policy.clone();
            async move {
                (
                    [(
                        axum::http::header::CONTENT_TYPE,
                        "text/plain; version=0.0.4",
                    )],
                    m.prometheus(&p),
                )
            }
        }),
    );
    axum::serve(listener, app)
        .with_graceful_shutdown(async move {
            let _ = stop.wait_for(|s| *s).await;
        })
        .await
}
