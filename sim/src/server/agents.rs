//! Registering and acting, and the places agents hold (see the module docs
//! of [`super`]: a silent agent's place, a token's place).

use std::time::{Duration, Instant};

use lcx_proto::sim_api::{
    ActRequest, ActResponse, MAX_HOLD_TICKS, MAX_KNOWN_WORDS, Pose, RegisterRequest,
    RegisterResponse, WakeOn,
};

use super::radio::{self, Mark, Radio};
use super::{ApiError, Inner, SimServer};
use crate::world::World;

/// Longest agent name, bytes.
pub const MAX_NAME_BYTES: usize = 256;

/// One body of the world and the agent that drives it.
pub(super) struct AgentSlot {
    pub(super) name: Option<String>,
    pub(super) last_seen: Instant,
    /// Acting, or registered and not yet silent past the timeout (the
    /// lockstep world waits for live agents).
    pub(super) live: bool,
    /// The tick of this agent's next decision: it has acted for every tick
    /// before `due` (lockstep waits for it at `due`; its answer is sent then).
    pub(super) due: u64,
    /// The hold in progress, when it can end early.
    pub(super) wake: Option<Wake>,
    /// Requests of this agent being answered now: a place with one is
    /// never given to a new registration.
    pub(super) in_flight: u32,
    /// Some agent registered here (a place made for a lower id than a
    /// token's is not, until its own robot registers).
    pub(super) claimed: bool,
}

impl AgentSlot {
    fn vacant() -> Self {
        AgentSlot {
            name: None,
            last_seen: Instant::now(),
            live: false,
            due: 0,
            wake: None,
            in_flight: 0,
            claimed: false,
        }
    }

    /// A new registration may take this place: nobody registered here, or
    /// its agent was stopped for its silence and has no request being
    /// answered.
    fn free(&self) -> bool {
        !self.live && self.in_flight == 0
    }

    /// A registration holds this place (what `/healthz` counts).
    pub(super) fn holds_place(&self) -> bool {
        self.claimed && !self.free()
    }
}

/// An early end of a hold the server watches for.
pub(super) struct Wake {
    on: WakeOn,
    /// Landmarks `landmark_enters_range` ignores (bitset): the agent's known
    /// ones plus those in range when the hold began.
    known: Vec<u32>,
    /// `radio_change` in a radio world: the agent's radio when the hold began.
    radio: Option<Mark>,
}

impl Wake {
    /// Whether a condition of the hold of `agent` holds at `tick`.
    pub(super) fn fired(
        &self,
        world: &World,
        agents: &[AgentSlot],
        radio: Option<&mut Radio>,
        agent: usize,
        tick: u64,
    ) -> bool {
        self.on
            .obstacle_within_m
            .is_some_and(|r| world.obstacle_distance(agent) <= r)
            || (self.on.landmark_enters_range
                && world.landmark_in_range_outside(agent, &self.known))
            || radio
                .zip(self.radio.as_ref())
                .is_some_and(|(radio, mark)| radio.changed(world, agents, agent, tick, mark))
    }
}

/// Counts a request of agent `idx` as being answered until dropped (also
/// when the request is abandoned half-way).
struct InFlight<'a> {
    server: &'a SimServer,
    idx: usize,
}

impl Drop for InFlight<'_> {
    fn drop(&mut self) {
        let mut g = self.server.lock();
        if let Some(a) = g.agents.get_mut(self.idx) {
            a.in_flight = a.in_flight.saturating_sub(1);
        }
    }
}

impl SimServer {
    /// Counts a request of `idx` as in flight; call with `g` held, and drop
    /// the guard only once `g` is released.
    fn in_flight<'a>(&'a self, g: &mut Inner, idx: usize) -> InFlight<'a> {
        g.agents[idx].in_flight += 1;
        InFlight { server: self, idx }
    }

    /// Adds a place with a new body at its start pose; returns its index.
    fn add_place(g: &mut Inner) -> usize {
        let start = g.world.start_pose(g.agents.len());
        let idx = g.world.add_agent(start);
        g.agents.push(AgentSlot::vacant());
        idx
    }

    /// The place of an open world's registration: a new one while the world
    /// has room, else one a silent agent gave up.
    fn open_place(&self, g: &mut Inner) -> Result<usize, ApiError> {
        if g.agents.len() < self.cfg.max_agents {
            return Ok(Self::add_place(g));
        }
        g.agents
            .iter()
            .position(AgentSlot::free)
            .ok_or(ApiError::WorldFull {
                max: self.cfg.max_agents,
            })
    }

    /// The place of agent `id`, named by its token (places up to it made,
    /// each body at its own start pose, so the bodies stay in id order).
    fn token_place(&self, g: &mut Inner, id: u64) -> Result<usize, ApiError> {
        let max = self.cfg.max_agents;
        let idx = usize::try_from(id)
            .ok()
            .filter(|&i| i < max)
            .ok_or(ApiError::OutsideWorld { agent: id, max })?;
        while g.agents.len() <= idx {
            Self::add_place(g);
        }
        Ok(idx)
    }

    /// Adds an agent; with `in_turn` in lockstep its answer waits for its
    /// turn at the current tick (see the module docs).
    pub async fn register(&self, req: RegisterRequest) -> Result<RegisterResponse, ApiError> {
        self.register_as(req, None).await
    }

    /// [`Self::register`] as the agent a token named (`Some(id)`: its own
    /// place, taken back if it held it), or in an open world (`None`).
    pub(super) async fn register_as(
        &self,
        req: RegisterRequest,
        token_agent: Option<u64>,
    ) -> Result<RegisterResponse, ApiError> {
        if let Some(n) = &req.name
            && n.len() > MAX_NAME_BYTES
        {
            return Err(ApiError::NameTooLong);
        }
        let (idx, start, _in_flight) = {
            let mut g = self.lock();
            if g.done {
                return Err(ApiError::WorldDone);
            }
            let idx = match token_agent {
                Some(id) => self.token_place(&mut g, id)?,
                None => self.open_place(&mut g)?,
            };
            let start = self.claim(&mut g, idx, req.name.clone());
            (idx, start, self.in_flight(&mut g, idx))
        };
        let limit = self.cfg.timeout * 4 + Duration::from_secs(1);
        self.wait_turn(idx, req.in_turn, limit).await;
        let mut g = self.lock();
        g.agents[idx].last_seen = Instant::now();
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
            radio: self.cfg.radio.as_ref().map(Radio::link),
        })
    }

    /// Gives place `idx` to a registering agent, live and due now; returns
    /// where its body is: the start pose as the map has it while the body
    /// stands there, else where it is now.
    fn claim(&self, g: &mut Inner, idx: usize, name: Option<String>) -> Pose {
        let tick = g.tick;
        let fresh = !g.agents[idx].claimed;
        if !fresh {
            // what the previous agent here ran into is not the new one's
            g.world.clear_events(idx);
            g.world.set_action(idx, [0.0; 3]);
        }
        let (put, now) = (g.world.start_pose(idx), g.world.pose(idx));
        let start = if fresh && (put.x, put.y) == (now.x, now.y) {
            put
        } else {
            now
        };
        tracing::info!(agent = idx, name = ?name, taken_over = !fresh, "agent registered");
        let a = &mut g.agents[idx];
        a.name = name;
        a.last_seen = Instant::now();
        a.live = true;
        a.due = tick;
        a.wake = None;
        a.claimed = true;
        if let Some(radio) = &mut g.radio {
            radio.claim(idx, tick);
        }
        start
    }

    pub async fn act(&self, mut req: ActRequest) -> Result<ActResponse, ApiError> {
        check_act(&req)?;
        let sizes = radio::check_messages(&req.radio, self.cfg.radio.is_some())?;
        let idx = req.agent as usize;
        let _in_flight = {
            let mut g = self.lock();
            if !g.agents.get(idx).is_some_and(|a| a.claimed) {
                return Err(ApiError::NoAgent(req.agent));
            }
            if g.done {
                return Err(ApiError::WorldDone);
            }
            Self::begin_act(&mut g, &mut req, &sizes);
            self.try_advance(&mut g);
            self.in_flight(&mut g, idx)
        };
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
        let Inner {
            world,
            agents,
            radio,
            tick,
            done,
            ..
        } = &mut *g;
        agents[idx].last_seen = Instant::now();
        Ok(ActResponse {
            tick: *tick,
            scan: world.scan(idx),
            collisions: world.drain_events(idx),
            done: *done,
            radio: radio.as_mut().map(|r| r.inbox(world, agents, idx, *tick)),
        })
    }

    /// Applies a checked act of a registered agent at the current tick: its
    /// action, its hold and what ends it, its radio messages.
    fn begin_act(g: &mut Inner, req: &mut ActRequest, sizes: &[u32]) {
        let idx = req.agent as usize;
        let Inner {
            world,
            agents,
            radio,
            tick,
            ..
        } = g;
        let tick = *tick;
        world.set_action(idx, req.action);
        if let Some(r) = radio.as_mut().filter(|_| !agents[idx].live) {
            r.live_changed();
        }
        let a = &mut agents[idx];
        a.last_seen = Instant::now();
        a.live = true;
        a.due = tick + u64::from(req.hold);
        let wake = (!req.wake.is_never()).then(|| {
            let mut known = std::mem::take(&mut req.known_landmarks);
            if req.wake.landmark_enters_range {
                world.insert_in_range(idx, &mut known);
            }
            let radio = match radio.as_mut() {
                Some(r) if req.wake.radio_change => Some(r.mark(world, agents, idx, tick)),
                _ => None,
            };
            Wake {
                on: req.wake,
                known,
                radio,
            }
        });
        agents[idx].wake = wake;
        if let Some(r) = radio {
            r.send(idx, tick, std::mem::take(&mut req.radio), sizes);
        }
    }
}

/// The checks of an act that need no world.
fn check_act(req: &ActRequest) -> Result<(), ApiError> {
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
    Ok(())
}
