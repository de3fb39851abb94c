//! The sim server: one shared world, agents register, act and sense over HTTP.
//!
//! Endpoints (bodies in [`lcx_proto::sim_api`]):
//! - `POST /v1/register` -> agent id, start pose, first scan, tick
//! - `POST /v1/act` -> waits for the agent's next decision tick (the next
//!   tick, or after `hold` ticks, or when a `wake` condition ends the hold
//!   early), then the scan, the contacts since the agent's previous decision,
//!   the tick and `done`
//! - `GET /v1/stream` -> a WebSocket: each text message is an act request,
//!   answered in order by the act response (or a status + error); the same
//!   exchange as `POST /v1/act` without an HTTP request per tick
//! - `GET /world` -> ground truth (for viewers and benchmarks only)
//! - `GET /healthz`
//!
//! Clocks:
//! - lockstep: the world advances one decision (`decision_steps` physics
//!   steps) when every live agent has acted for the current tick. Requests
//!   marked `in_turn` are answered in id order within a tick: agent k's
//!   answer (or registration) waits until every live agent below k that is
//!   due at the same tick has acted for it. An agent that settles its server
//!   exchanges before acting (the LCX agent does in lockstep) therefore
//!   decides on a replica and a server state that no timing can change: a
//!   run is a function of its seed, binaries and policy. An agent
//!   that has not acted for longer than `timeout` is marked not live and
//!   stopped (zero velocity), so it cannot stall the others; it is live again
//!   as soon as it acts.
//! - realtime: physics at a fixed 1/dt (50 Hz); a decision tick every
//!   `decision_steps` steps; `act` sets the command at once and answers at the
//!   next tick. Agents silent past `timeout` are stopped too.

use std::future::Future;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use axum::extract::State;
use axum::extract::rejection::JsonRejection;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::response::Response;
use axum::routing::{get, post};
use axum::serve::ListenerExt;
use axum::{Json, Router};
use lcx_proto::sim_api::{
    ActRequest, ActResponse, AgentState, Health, MAX_HOLD_TICKS, MAX_KNOWN_WORDS, RegisterRequest,
    RegisterResponse, STREAM_PATH, STREAM_READ_BUFFER, StreamError, WakeOn, WorldState,
};
use tokio::sync::watch;

use crate::scenario::MapFile;
use crate::world::{World, WorldConfig};

mod error;

pub use error::ApiError;
/// How the world advances (defined with the wire types, so the launcher and
/// the agent share it).
pub use lcx_proto::sim_api::Clock;

/// Server settings.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub clock: Clock,
    /// Silence after which an agent counts as stopped.
    pub timeout: Duration,
    /// Most agents that may register (past the map's start poses, agents
    /// start on the default corner pattern, 3 m further in per round).
    pub max_agents: usize,
    /// The world is done after this many decision ticks.
    pub max_ticks: Option<u64>,
    /// Lockstep holds tick 0 until this many agents have registered (or
    /// `start_grace` has passed), so no agent gets a head start while the
    /// others are still starting. 0 = start with the first agent.
    pub wait_for: usize,
    /// Longest wait for `wait_for` agents.
    pub start_grace: Duration,
    pub world: WorldConfig,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            clock: Clock::Lockstep,
            timeout: Duration::from_secs(2),
            max_agents: 4,
            max_ticks: None,
            wait_for: 0,
            start_grace: Duration::from_secs(30),
            world: WorldConfig::default(),
        }
    }
}

struct AgentSlot {
    name: Option<String>,
    last_seen: Instant,
    live: bool,
    /// The tick of this agent's next decision: it has acted for every tick
    /// before `due` (lockstep waits for it at `due`; its answer is sent then).
    due: u64,
    /// The hold in progress, when it can end early.
    wake: Option<Wake>,
}

/// An early end of a hold the server watches for.
struct Wake {
    on: WakeOn,
    /// Landmarks `landmark_enters_range` ignores (bitset): the agent's known
    /// ones plus those in range when the hold began.
    known: Vec<u32>,
}

impl Wake {
    fn fired(&self, world: &World, agent: usize) -> bool {
        self.on
            .obstacle_within_m
            .is_some_and(|r| world.obstacle_distance(agent) <= r)
            || (self.on.landmark_enters_range
                && world.landmark_in_range_outside(agent, &self.known))
    }
}

struct Inner {
    world: World,
    agents: Vec<AgentSlot>,
    tick: u64,
    done: bool,
    /// When the server was made (for `start_grace`).
    started: Instant,
}

/// The shared server state (cheap to clone).
#[derive(Clone)]
pub struct SimServer {
    inner: Arc<Mutex<Inner>>,
    /// Bumped when the tick advances and, in lockstep, when an agent acts
    /// or is found silent: waiting answers re-check whether their turn came.
    progress_tx: Arc<watch::Sender<u64>>,
    cfg: Arc<ServerConfig>,
}

impl SimServer {
    pub fn new(map: MapFile, cfg: ServerConfig) -> SimServer {
        let world = World::new(map, cfg.world.clone());
        let (tx, _rx) = watch::channel(0u64);
        SimServer {
            inner: Arc::new(Mutex::new(Inner {
                world,
                agents: Vec::new(),
                tick: 0,
                done: false,
                started: Instant::now(),
            })),
            progress_tx: Arc::new(tx),
            cfg: Arc::new(cfg),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn config(&self) -> &ServerConfig {
        &self.cfg
    }

    pub fn tick(&self) -> u64 {
        self.lock().tick
    }

    /// Ground truth.
    pub fn world_state(&self) -> WorldState {
        let g = self.lock();
        let map = g.world.map();
        WorldState {
            tick: g.tick,
            step: g.world.steps(),
            done: g.done,
            clock: self.cfg.clock.as_str().into(),
            drive: self.cfg.world.drive,
            encoder: self.cfg.world.encoder,
            arena: map.arena,
            seed: map.seed,
            agents: g
                .agents
                .iter()
                .enumerate()
                .map(|(i, a)| AgentState {
                    id: i as u32,
                    name: a.name.clone(),
                    pose: g.world.pose(i),
                    action: g.world.action(i),
                    live: a.live,
                    collisions: g.world.collision_count(i),
                })
                .collect(),
            landmarks: map.landmarks.clone(),
            obstacles: map.obstacles.clone(),
        }
    }

    /// Lockstep: advance while every live agent has acted for the current
    /// tick (several ticks at once while every agent holds its action).
    fn try_advance(&self, g: &mut Inner) {
        if self.cfg.clock != Clock::Lockstep || g.done {
            return;
        }
        if g.tick == 0
            && g.agents.len() < self.cfg.wait_for
            && g.started.elapsed() < self.cfg.start_grace
        {
            return;
        }
        let mut advanced = false;
        while !g.done
            && g.agents.iter().any(|a| a.live)
            && g.agents.iter().all(|a| !a.live || a.due > g.tick)
        {
            g.world.decision_step();
            Self::next_tick(&self.cfg, g);
            advanced = true;
        }
        if advanced {
            self.bump();
        }
    }

    /// Wakes every waiting answer to re-check its turn.
    fn bump(&self) {
        self.progress_tx.send_modify(|n| *n = n.wrapping_add(1));
    }

    /// True when agent `idx`, due at the current tick, may be answered:
    /// always in realtime or when `in_turn` is off; in lockstep otherwise
    /// once every live agent below it that is due now has acted for this tick.
    fn turn_came(&self, g: &Inner, idx: usize, in_turn: bool) -> bool {
        !in_turn
            || self.cfg.clock != Clock::Lockstep
            || g.agents[..idx].iter().all(|a| !a.live || a.due > g.tick)
    }

    /// Waits (at most `limit`) until agent `idx` is due and, with
    /// `in_turn`, its turn came; or the world is done.
    async fn wait_turn(&self, idx: usize, in_turn: bool, limit: Duration) {
        let mut rx = self.progress_tx.subscribe();
        let _ = tokio::time::timeout(limit, async {
            loop {
                rx.borrow_and_update();
                let ready = {
                    let g = self.lock();
                    g.done || (g.tick >= g.agents[idx].due && self.turn_came(&g, idx, in_turn))
                };
                if ready || rx.changed().await.is_err() {
                    return;
                }
            }
        })
        .await;
    }

    /// One tick passed: count it, end holds whose wake condition fired.
    fn next_tick(cfg: &ServerConfig, g: &mut Inner) {
        g.tick += 1;
        if let Some(max) = cfg.max_ticks
            && g.tick >= max
        {
            g.done = true;
        }
        let tick = g.tick;
        let Inner { world, agents, .. } = g;
        for (i, a) in agents.iter_mut().enumerate() {
            if a.due > tick && a.wake.as_ref().is_some_and(|w| w.fired(world, i)) {
                a.due = tick;
            }
            if a.due <= tick {
                a.wake = None;
            }
        }
    }

    fn finish_tick(&self, g: &mut Inner) {
        Self::next_tick(&self.cfg, g);
        self.bump();
    }

    /// Mark agents silent past the timeout as stopped; lockstep may advance.
    fn watchdog(&self) {
        let mut g = self.lock();
        let now = Instant::now();
        let tick = g.tick;
        let mut changed = false;
        for i in 0..g.agents.len() {
            let a = &g.agents[i];
            let waiting_on = a.due <= tick;
            if a.live && waiting_on && now.duration_since(a.last_seen) > self.cfg.timeout {
                tracing::info!(agent = i, tick, "agent silent past the timeout: stopped");
                g.agents[i].live = false;
                g.world.set_action(i, [0.0; 3]);
                changed = true;
            }
        }
        // Also re-checked at tick 0, where `start_grace` may just have run out.
        if changed || tick == 0 {
            self.try_advance(&mut g);
        }
        if changed {
            self.bump();
        }
    }

    /// The clock task: the watchdog in lockstep, the 50 Hz loop in realtime.
    pub async fn clock_loop(self) {
        match self.cfg.clock {
            Clock::Lockstep => {
                let period = (self.cfg.timeout / 8).max(Duration::from_millis(5));
                let mut iv = tokio::time::interval(period);
                iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                loop {
                    iv.tick().await;
                    self.watchdog();
                }
            }
            Clock::Realtime => {
                let dt = Duration::from_secs_f32(self.cfg.world.dt);
                let mut iv = tokio::time::interval(dt);
                iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
                loop {
                    iv.tick().await;
                    self.watchdog();
                    let mut g = self.lock();
                    if g.done {
                        continue;
                    }
                    g.world.physics_step();
                    if g.world
                        .steps()
                        .is_multiple_of(self.cfg.world.decision_steps as u64)
                    {
                        self.finish_tick(&mut g);
                    }
                }
            }
        }
    }

    /// Adds an agent; with `in_turn` in lockstep its answer waits for its
    /// turn at the current tick (see the module docs).
    pub async fn register(&self, req: RegisterRequest) -> Result<RegisterResponse, ApiError> {
        if let Some(n) = &req.name
            && n.len() > 256
        {
            return Err(ApiError::NameTooLong);
        }
        let (idx, start) = {
            let mut g = self.lock();
            if g.agents.len() >= self.cfg.max_agents {
                return Err(ApiError::WorldFull {
                    max: self.cfg.max_agents,
                });
            }
            if g.done {
                return Err(ApiError::WorldDone);
            }
            let k = g.agents.len();
            let start = g.world.start_pose(k);
            let idx = g.world.add_agent(start);
            let due = g.tick;
            g.agents.push(AgentSlot {
                name: req.name.clone(),
                last_seen: Instant::now(),
                live: true,
                due,
                wake: None,
            });
            tracing::info!(agent = idx, name = ?req.name, "agent registered");
            (idx, start)
        };
        let limit = self.cfg.timeout * 4 + Duration::from_secs(1);
        self.wait_turn(idx, req.in_turn, limit).await;
        let g = self.lock();
        Ok(RegisterResponse {
            agent: idx as u32,
            start,
            scan: g.world.scan(idx),
            tick: g.tick,
            decision_steps: self.cfg.world.decision_steps,
            dt: self.cfg.world.dt,
            clock: self.cfg.clock.as_str().into(),
            drive: self.cfg.world.drive,
            encoder: self.cfg.world.encoder,
        })
    }

    pub async fn act(&self, mut req: ActRequest) -> Result<ActResponse, ApiError> {
        if req.action.iter().any(|v| !v.is_finite()) {
            return Err(ApiError::NonFiniteAction);
        }
        if !(1..=MAX_HOLD_TICKS).contains(&req.hold) {
            return Err(ApiError::BadHold(req.hold));
        }
        if let Some(r) = req.wake.obstacle_within_m
            && !(r.is_finite() && r >= 0.0)
        {
            return Err(ApiError::BadWakeDistance(r));
        }
        if req.known_landmarks.len() > MAX_KNOWN_WORDS {
            return Err(ApiError::TooManyKnownWords);
        }
        let idx = req.agent as usize;
        {
            let mut g = self.lock();
            if idx >= g.agents.len() {
                return Err(ApiError::NoAgent(req.agent));
            }
            if g.done {
                return Err(ApiError::WorldDone);
            }
            g.world.set_action(idx, req.action);
            let tick = g.tick;
            let wake = (!req.wake.is_never()).then(|| {
                let mut known = std::mem::take(&mut req.known_landmarks);
                if req.wake.landmark_enters_range {
                    g.world.insert_in_range(idx, &mut known);
                }
                Wake {
                    on: req.wake,
                    known,
                }
            });
            let a = &mut g.agents[idx];
            a.last_seen = Instant::now();
            a.live = true;
            a.due = tick + u64::from(req.hold);
            a.wake = wake;
            self.try_advance(&mut g);
        }
        // the next agent's turn at this tick may have come
        self.bump();
        // Answer at the agent's next decision tick; a realtime hold takes its
        // length in world time, lockstep as long as the slowest agent.
        let held = Duration::from_secs_f32(
            self.cfg.world.dt * self.cfg.world.decision_steps as f32 * req.hold as f32,
        );
        let limit = self.cfg.timeout * 4 + Duration::from_secs(1) + held;
        self.wait_turn(idx, req.in_turn, limit).await;
        let mut g = self.lock();
        g.agents[idx].last_seen = Instant::now();
        let collisions = g.world.drain_events(idx);
        Ok(ActResponse {
            tick: g.tick,
            scan: g.world.scan(idx),
            collisions,
            done: g.done,
        })
    }
}

async fn register(
    State(s): State<SimServer>,
    body: Result<Json<RegisterRequest>, JsonRejection>,
) -> Result<Json<RegisterResponse>, ApiError> {
    let Json(req) = body?;
    Ok(Json(s.register(req).await?))
}

async fn act(
    State(s): State<SimServer>,
    body: Result<Json<ActRequest>, JsonRejection>,
) -> Result<Json<ActResponse>, ApiError> {
    let Json(req) = body?;
    Ok(Json(s.act(req).await?))
}

async fn stream(State(s): State<SimServer>, ws: WebSocketUpgrade) -> Response {
    // Messages are a few KiB; the 128 KiB default read buffer is zeroed
    // before every read, which cost more than the rest of the exchange.
    ws.read_buffer_size(STREAM_READ_BUFFER)
        .on_upgrade(move |socket| serve_stream(s, socket))
}

/// One agent's act stream: requests are answered one at a time, in order.
async fn serve_stream(s: SimServer, mut socket: WebSocket) {
    while let Some(msg) = socket.recv().await {
        let text = match msg {
            Ok(Message::Text(t)) => t,
            Ok(Message::Binary(b)) => match String::from_utf8(b.to_vec()) {
                Ok(t) => t.into(),
                Err(_) => {
                    if send_stream_error(&mut socket, ApiError::NotUtf8)
                        .await
                        .is_err()
                    {
                        return;
                    }
                    continue;
                }
            },
            Ok(Message::Close(_)) | Err(_) => return,
            // pings are answered by the WebSocket layer
            Ok(Message::Ping(_) | Message::Pong(_)) => continue,
        };
        let reply = match serde_json::from_str::<ActRequest>(text.as_str()) {
            Ok(req) => s.act(req).await,
            Err(e) => Err(ApiError::BadActRequest(e)),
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

/// Ground truth, readable from any origin: the live viewer is a page of the
/// LCX server (another port), and `/world` holds nothing a client could change.
async fn world(State(s): State<SimServer>) -> impl axum::response::IntoResponse {
    (
        [(axum::http::header::ACCESS_CONTROL_ALLOW_ORIGIN, "*")],
        Json(s.world_state()),
    )
}

async fn healthz(State(s): State<SimServer>) -> Json<Health> {
    let g = s.lock();
    Json(Health {
        status: "ok".into(),
        tick: g.tick,
        agents: g.agents.len(),
    })
}

async fn not_found() -> ApiError {
    ApiError::NotFound
}

/// The HTTP routes.
pub fn app(state: SimServer) -> Router {
    Router::new()
        .route("/v1/register", post(register))
        .route("/v1/act", post(act))
        .route(STREAM_PATH, get(stream))
        .route("/world", get(world))
        .route("/healthz", get(healthz))
        .fallback(not_found)
        .with_state(state)
}

/// Serve the same API on a Unix socket until `shutdown` resolves, for agents
/// on this machine (`lcx-sim serve --socket PATH`): a lockstep tick costs
/// less kernel time than over loopback TCP. Runs no clock task: [`run`] does,
/// and both must share one `state`.
pub async fn run_unix(
    listener: tokio::net::UnixListener,
    state: SimServer,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    if let Ok(addr) = listener.local_addr() {
        tracing::info!(socket = ?addr.as_pathname(), "sim server listening on a Unix socket too");
    }
    axum::serve(listener, app(state))
        .with_graceful_shutdown(shutdown)
        .await
}

/// Serve until `shutdown` resolves; runs the clock task alongside.
pub async fn run(
    listener: tokio::net::TcpListener,
    state: SimServer,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let addr = listener.local_addr()?;
    tracing::info!(%addr, clock = state.cfg.clock.as_str(), "sim server listening");
    let clock = tokio::spawn(state.clone().clock_loop());
    // small request/answer messages: no Nagle delay behind the previous answer
    let listener = listener.tap_io(|tcp| {
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::debug!(error = %e, "cannot set TCP_NODELAY");
        }
    });
    let res = axum::serve(listener, app(state))
        .with_graceful_shutdown(shutdown)
        .await;
    clock.abort();
    res
}
