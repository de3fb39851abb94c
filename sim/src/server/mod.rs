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
//! - `GET /world` -> ground truth (for viewers and benchmarks only), with
//!   the radio's links and counters in a radio world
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

//!
//! Places: an agent that has been stopped for its silence and has no
//! request being answered gives its place up. A registration that finds
//! the world full takes such a place (the body stays where it stopped, and
//! `start` says where that is); until then the silent agent may come back
//! by acting, as before. So clients that register and never act cannot
//! keep a robot out for longer than `timeout`.
//!
//! Tokens ([`ServerConfig::tokens`]): with them, registering, acting and
//! opening the act stream need `Authorization: Bearer <token>` (the scheme
//! in any case); the token names the agent. A registration becomes the
//! agent its token names (a place is made for every id up to it, each body
//! at its own start pose, so the bodies are in id order whoever comes
//! first), registering again takes the place back, and an act (over HTTP or
//! on the stream) for any other agent is refused with a 403; no token or an
//! unknown one is a 401. Without tokens the sim is open: ids go in
//! registration order and any client may act for any agent (the training
//! bindings and ad-hoc use).
//!
//! Radio ([`ServerConfig::radio`], `--comms radio`): the sim lends every
//! robot a radio. An act's `radio` messages leave at its tick within the
//! robot's budget and reach the live robots in reach at the tick's end
//! (range, obstacles, seeded loss: [`lcx_proto::radio`]); every act answer
//! carries the robot's inbox, the peers it hears and the base station's
//! reach, and a hold may end on `wake.radio_change`. Without a radio
//! (`--comms global`) an act with messages is refused and no answer has a
//! radio field.
//!
//! Files: `agents` (registering and acting, the places), `clock` (the
//! lockstep advance, turns, the watchdog, the clock task), `radio` (the
//! radio and its reach table), `routes` (the router, body limits),
//! `stream` (the act stream), `auth` (tokens), `serve` (the accept loop
//! and its limits), `error`.

use std::sync::atomic::AtomicUsize;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use lcx_common::tokens::Tokens;
use lcx_proto::radio::RadioSettings;
use lcx_proto::sim_api::{AgentState, Health, WorldState};
use tokio::sync::watch;

use crate::scenario::MapFile;
use crate::world::{World, WorldConfig};

mod agents;
mod auth;
mod clock;
mod error;
mod radio;
mod routes;
mod serve;
mod stream;

pub use error::ApiError;
/// How the world advances (defined with the wire types, so the launcher and
/// the agent share it).
pub use lcx_proto::sim_api::Clock;
pub use routes::{MAX_ACT_BYTES, MAX_REGISTER_BYTES, app};
pub use serve::{Limits, READ_BUFFER_BYTES, run, run_unix};

/// Server settings.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub clock: Clock,
    /// Silence after which an agent counts as stopped (and, with no request
    /// being answered, gives its place up).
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
    /// The agents' tokens: registering and acting need the agent's own
    /// (see the module docs). `None`: anyone may register and act.
    pub tokens: Option<Tokens>,
    /// Connection limits and timeouts.
    pub limits: Limits,
    /// `--comms radio`: the radio the sim lends every robot (see the
    /// module docs). `None` (`--comms global`): no radio, and no answer
    /// carries a radio field.
    pub radio: Option<RadioSettings>,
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
            tokens: None,
            limits: Limits::default(),
            radio: None,
        }
    }
}

struct Inner {
    world: World,
    /// One place per body of the world, by agent id.
    agents: Vec<agents::AgentSlot>,
    tick: u64,
    done: bool,
    /// When the server was made (for `start_grace`).
    started: Instant,
    /// The radio, in a `--comms radio` world.
    radio: Option<radio::Radio>,
}

/// The shared server state (cheap to clone).
#[derive(Clone)]
pub struct SimServer {
    inner: Arc<Mutex<Inner>>,
    /// Bumped when the tick advances and, in lockstep, when an agent acts
    /// or is found silent: waiting answers re-check whether their turn came.
    progress_tx: Arc<watch::Sender<u64>>,
    cfg: Arc<ServerConfig>,
    /// Connections open on every listener.
    connections: Arc<AtomicUsize>,
}

impl SimServer {
    pub fn new(map: MapFile, cfg: ServerConfig) -> SimServer {
        let radio = cfg.radio.map(|s| radio::Radio::new(s, map.seed));
        let world = World::new(map, cfg.world.clone());
        let (tx, _rx) = watch::channel(0u64);
        SimServer {
            inner: Arc::new(Mutex::new(Inner {
                world,
                agents: Vec::new(),
                tick: 0,
                done: false,
                started: Instant::now(),
                radio,
            })),
            progress_tx: Arc::new(tx),
            cfg: Arc::new(cfg),
            connections: Arc::new(AtomicUsize::new(0)),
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

    /// Connections open now on every listener serving this world (HTTP
    /// connections and act streams).
    pub fn open_connections(&self) -> usize {
        self.connections.load(std::sync::atomic::Ordering::Relaxed)
    }

    fn open_connections_counter(&self) -> Arc<AtomicUsize> {
        Arc::clone(&self.connections)
    }

    /// Ground truth: every body, registered or not.
    pub fn world_state(&self) -> WorldState {
        let mut g = self.lock();
        let g = &mut *g;
        let radio = g
            .radio
            .as_mut()
            .map(|r| r.state(&g.world, &g.agents, g.tick));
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
            radio,
        }
    }

    /// `GET /healthz`: the tick and the registrations that hold a place.
    pub fn health(&self) -> Health {
        let g = self.lock();
        Health {
            status: "ok".into(),
            tick: g.tick,
            agents: g.agents.iter().filter(|a| a.holds_place()).count(),
        }
    }
}
