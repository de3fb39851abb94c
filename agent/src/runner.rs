//! The robot's loop: register with the sim, then scan -> encode -> policy ->
//! act, pushing observations into the outbox that the uplink task flushes;
//! the run's settings and its summary.

use std::error::Error;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

use lcx_proto::agent_api::{
    ReplicaFile, RunSummary, SimTransport, StopReason, SummaryEvent, TeamSummary,
};
use lcx_proto::grid_sensor::EncoderLayout;
use lcx_proto::sensor::{OBS_LEN, Scan};
use lcx_proto::sim_api::{ActRequest, ActResponse, Clock, MAX_HOLD_TICKS, RegisterResponse};
use tokio::sync::watch;

use crate::metrics::AgentMetrics;
use crate::outbox::{Outbox, PushOutcome};
use crate::policy::{Action, ActionMask, Policy, PolicyError, Registration, Sensed};
use crate::sim_link::{ActOutcome, RegisterError, SimCallError, SimLink};
use crate::team::Team;
use crate::uplink::{Uplink, UplinkConfig};

mod records;

use records::{ObservationsLog, append_file, write_json_file, write_replica_file};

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
    /// Lockstep: the longest wait, before each act, for the server to answer
    /// this agent's exchanges, so that every decision sees the answers to
    /// everything sent before it and a run is a function of its seed. Past
    /// it the agent acts anyway (the run goes on, no longer reproducible);
    /// below the sim's silence timeout, so a slow server never makes the
    /// sim stop the robot.
    pub settle_limit: Duration,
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
    /// Append every acknowledgement here (see [`UplinkConfig::acks_log`]).
    pub acks_log: Option<PathBuf>,
    /// Write the replica here on exit: `{"agent":A,"version":V,"simplices":[[...],...]}`.
    pub replica_out: Option<PathBuf>,
    /// Radio mode: write the team replica here on exit ([`TeamFile`]).
    ///
    /// [`TeamFile`]: lcx_proto::agent_api::TeamFile
    pub team_out: Option<PathBuf>,
    /// Send a policy's hold hints to the sim (one request per open-loop leg);
    /// false decides at every tick (`--no-hold`).
    pub holds: bool,
    /// How acts travel to the sim: one kept-open WebSocket (the default) or
    /// one HTTP request each.
    pub sim_transport: SimTransport,
    /// The token for a server that checks them (set directly, or from
    /// `tokens_file` after registration).
    pub token: crate::auth::SharedToken,
    /// The tokens file to take this agent's token from, by its id.
    pub tokens_file: Option<PathBuf>,
    /// Open the act stream on this Unix socket of the sim (`lcx-sim serve
    /// --socket`) instead of its TCP port: same messages, less kernel time
    /// per tick. Registration and HTTP acts still use `sim`.
    pub sim_socket: Option<std::path::PathBuf>,
}

impl RunConfig {
    pub fn new(sim: impl Into<String>, server: impl Into<String>) -> Self {
        Self {
            sim: sim.into().trim_end_matches('/').to_string(),
            server: server.into().trim_end_matches('/').to_string(),
            name: None,
            agent_id: None,
            token: crate::auth::SharedToken::default(),
            tokens_file: None,
            max_decisions: None,
            register_attempts: 10,
            settle_limit: Duration::from_secs(1),
            sim_timeout: Duration::from_secs(10),
            sim_give_up: Duration::from_secs(30),
            server_timeout: Duration::from_secs(2),
            final_flush: Duration::from_secs(5),
            log_every: Duration::from_secs(10),
            observations_log: None,
            acks_log: None,
            replica_out: None,
            team_out: None,
            holds: true,
            sim_transport: SimTransport::Ws,
            sim_socket: None,
        }
    }
}

/// Why a run ended with an error.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Register(#[from] RegisterError),
    #[error("the sim at {url} failed for {secs:.0} s in a row")]
    SimLost {
        url: String,
        secs: f64,
        /// The last failure.
        #[source]
        last: SimCallError,
        /// What the run did until then (printed before the error).
        summary: Box<RunSummary>,
    },
    #[error("the server refused this agent's observations: {message}")]
    ServerRefused {
        message: String,
        /// What the run did until then (printed before the error).
        summary: Box<RunSummary>,
    },
    #[error("the policy failed")]
    Policy(#[source] PolicyError),
    #[error(
        "the policy {policy} plans on the server, which a world served with --comms radio puts out of reach; use an ONNX policy or greedy"
    )]
    PlannerOutOfReach { policy: String },
    #[error("no token for this agent")]
    Token(#[from] lcx_common::tokens::TokensError),
    #[error("cannot write {}", path.display())]
    Output {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Runs one robot until `max_decisions`, the sim's `done`, or `stop` turns true.
pub async fn run(
    config: RunConfig,
    mut policy: Box<dyn Policy>,
    metrics: Arc<AgentMetrics>,
    mut stop: watch::Receiver<bool>,
) -> Result<RunSummary, RunError> {
    // An agent told its id takes its token now: a sim with tokens
    // registers it only with it (and makes it that agent).
    if let Some(id) = config.agent_id {
        crate::auth::resolve(&config.token, config.tokens_file.as_deref(), id)?;
    }
    let mut link = SimLink::new(&config.sim, config.sim_transport, config.sim_socket.clone())
        .with_token(config.token.clone());
    let reg = tokio::select! {
        r = link.register(config.name.clone(), config.register_attempts, config.sim_timeout, &metrics) => r?,
        _ = stop.wait_for(|s| *s) => {
            // stopped before the sim answered (in lockstep a late robot waits
            // for its turn): nothing observed, the replica is empty
            if let Some(path) = &config.replica_out {
                write_replica_file(path, &ReplicaFile {
                    agent: config.agent_id.unwrap_or_default(),
                    simplices: Vec::new(),
                    version: 0,
                })?;
            }
            return Ok(summary(StopReason::Shutdown, 0, Instant::now(), &metrics, policy.as_ref(), [0; 3]));
        }
    };
    if reg.radio.is_some() && policy.plans_on_the_server() {
        return Err(RunError::PlannerOutOfReach {
            policy: policy.name().to_owned(),
        });
    }
    let agent = config.agent_id.unwrap_or(u64::from(reg.agent));
    crate::auth::resolve(&config.token, config.tokens_file.as_deref(), agent)?;
    metrics.agent.store(agent, Relaxed);
    policy.on_registered(&Registration {
        agent,
        decision_period_s: reg.decision_steps as f32 * reg.dt,
        drive: reg.drive,
    });
    tracing::info!(agent, sim_agent = reg.agent, tick = reg.tick, clock = %reg.clock, drive = %reg.drive, encoder = %reg.encoder, start = ?reg.start, policy = policy.name(), "registered with the sim");
    let mut robot = Robot::start(&config, policy, metrics, link, reg, agent)?;
    let stop_reason = loop {
        if let Some(reason) = robot.stop_before_deciding(&stop) {
            break reason;
        }
        if let Some(message) = robot.uplink.refused() {
            let summary = Box::new(robot.finish(StopReason::ServerRefused).await?);
            return Err(RunError::ServerRefused { message, summary });
        }
        let action = robot.decide().await?;
        robot.settle_in_lockstep().await;
        let resp = match robot.act(&action, &mut stop).await? {
            Some(resp) if !*stop.borrow() => resp,
            _ => break StopReason::Shutdown,
        };
        if robot.take_answer(resp) {
            break StopReason::SimDone;
        }
        robot.log_metrics_now_and_then();
    };
    robot.finish(stop_reason).await
}

/// One registered robot's state between decisions.
struct Robot<'a> {
    config: &'a RunConfig,
    policy: Box<dyn Policy>,
    metrics: Arc<AgentMetrics>,
    link: SimLink,
    uplink: Uplink,
    /// Radio mode (the sim lent a radio): the team replica and the radio's
    /// state; `None` in global mode.
    team: Option<Team>,
    observations_log: Option<ObservationsLog>,
    /// The id used with the server.
    agent: u64,
    /// The id the sim gave out (acts carry it).
    sim_agent: u32,
    /// Seconds of world time per decision tick.
    period_s: f32,
    scan: Scan,
    /// The layout `obs` is encoded in (the world's, or the policy's own).
    encoder: EncoderLayout,
    /// The sim tick of `scan`.
    tick: u64,
    /// The sim runs in lockstep: settle exchanges before each act.
    lockstep: bool,
    /// Times the settle wait ran out (warned about once).
    settle_timeouts: u64,
    /// Ticks since the previous decision (0 before the first).
    elapsed: u32,
    obs: Box<[f32; OBS_LEN]>,
    decisions: u64,
    started: Instant,
    last_log: Instant,
}

impl<'a> Robot<'a> {
    /// Opens the observations log and starts the uplink.
    fn start(
        config: &'a RunConfig,
        policy: Box<dyn Policy>,
        metrics: Arc<AgentMetrics>,
        link: SimLink,
        reg: RegisterResponse,
        agent: u64,
    ) -> Result<Self, RunError> {
        let observations_log = match &config.observations_log {
            Some(path) => Some(ObservationsLog::open(path)?),
            None => None,
        };
        let mut uplink_cfg = UplinkConfig::new(config.server.clone());
        uplink_cfg.request_timeout = config.server_timeout;
        uplink_cfg.token = config.token.clone();
        if let Some(path) = &config.acks_log {
            let file = append_file(path)?;
            uplink_cfg.acks_log = Some(Arc::new(std::sync::Mutex::new(file)));
        }
        let uplink = Uplink::start(Outbox::new(agent), uplink_cfg, metrics.clone());
        let token = config.token.get().cloned();
        let team = reg.radio.map(|link| Team::new(agent, token, link));
        if team.is_some() {
            // out of the base's reach until an answer says otherwise
            uplink.set_reachable(false);
        }
        let encoder = policy.encoder(reg.encoder);
        Ok(Self {
            config,
            policy,
            metrics,
            link,
            uplink,
            team,
            observations_log,
            agent,
            sim_agent: reg.agent,
            period_s: reg.decision_steps as f32 * reg.dt,
            encoder,
            lockstep: reg.clock == Clock::Lockstep.as_str(),
            settle_timeouts: 0,
            scan: reg.scan,
            tick: reg.tick,
            elapsed: 0,
            obs: Box::new([0.0f32; OBS_LEN]),
            decisions: 0,
            started: Instant::now(),
            last_log: Instant::now(),
        })
    }

    /// Why the run ends before the next decision, if it does.
    fn stop_before_deciding(&self, stop: &watch::Receiver<bool>) -> Option<StopReason> {
        if *stop.borrow() {
            Some(StopReason::Shutdown)
        } else if self
            .config
            .max_decisions
            .is_some_and(|n| self.decisions >= n)
        {
            Some(StopReason::MaxDecisions)
        } else {
            None
        }
    }

    /// Encode -> policy -> outbox: one decision. A policy error ends the run
    /// (after a final flush).
    async fn decide(&mut self) -> Result<Action, RunError> {
        let t0 = Instant::now();
        let team = self.team.as_ref();
        let (undetected_in_sight, full) = self.uplink.with_outbox(|ob| {
            let detected = |id| ob.is_detected(id) || team.is_some_and(|t| t.is_detected(id));
            self.encoder
                .encode_into(&self.scan, detected, &mut self.obs[..]);
            let n = self
                .scan
                .landmarks
                .iter()
                .filter(|l| l.in_sight && !detected(l.id))
                .count();
            (n, ob.is_full())
        });
        let mask = ActionMask {
            observe_allowed: !full,
        };
        let sensed = Sensed {
            obs: &self.obs,
            scan: &self.scan,
            undetected_in_sight,
            elapsed: self.elapsed,
        };
        let ti = Instant::now();
        let action = match self.policy.decide(&sensed, mask) {
            Ok(a) => a,
            Err(e) => {
                let unacked = self.uplink.shutdown_keep(self.config.final_flush).await;
                tracing::error!(
                    error = &e as &dyn Error,
                    unacked,
                    "the policy failed; stopping after a final flush"
                );
                return Err(RunError::Policy(e));
            }
        };
        self.metrics.record_inference(ti.elapsed());
        self.decisions += 1;
        AgentMetrics::add(&self.metrics.decisions, 1);
        if action.observe {
            self.observe();
        }
        self.metrics.record_decision(t0.elapsed());
        Ok(action)
    }

    /// Queues the landmarks in sight as one observation (and logs it).
    fn observe(&mut self) {
        AgentMetrics::add(&self.metrics.observe_decisions, 1);
        let ids = self.scan.visible_ids();
        if let PushOutcome::Queued(seq) = self.uplink.push_at(&ids, Some(self.tick)) {
            tracing::trace!(seq, "observation queued");
            if let Some(team) = &mut self.team {
                team.record_own(seq, &ids, Some(self.tick));
            }
            if let Some(log) = &mut self.observations_log
                && !log.append(self.agent, seq, &ids)
            {
                self.observations_log = None;
            }
        }
    }

    /// Lockstep: waits (at most `settle_limit`) until the server has
    /// answered everything this robot sent, so the next decision does not
    /// depend on how fast the server or this machine is.
    async fn settle_in_lockstep(&mut self) {
        if !self.lockstep || self.uplink.settle(self.config.settle_limit).await {
            return;
        }
        self.settle_timeouts += 1;
        if self.settle_timeouts == 1 {
            tracing::warn!(
                limit_ms = self.config.settle_limit.as_millis() as u64,
                "the server did not answer within the settle limit; acting anyway (this lockstep run is no longer a function of its seed)"
            );
        }
    }

    /// The act for `action`: its command, and its hold when holds are on.
    fn act_request(&mut self, action: &Action) -> ActRequest {
        let mut req = ActRequest::new(self.sim_agent, action.command());
        // answered in id order within a tick (lockstep; the sim ignores it in realtime)
        req.in_turn = true;
        if self.config.holds && action.hold > 1 {
            req.hold = action.hold.min(MAX_HOLD_TICKS);
            req.wake = action.wake;
            // a robot on the radio answers what it hears without waiting out the hold
            req.wake.radio_change = self.team.is_some();
            if req.wake.landmark_enters_range {
                // only landmarks new to this robot should end the hold
                req.known_landmarks = self.uplink.with_outbox(|ob| ob.detected_bitset());
                if let Some(team) = &mut self.team {
                    team.add_detected_bits(&mut req.known_landmarks);
                }
            }
        }
        if let Some(team) = &mut self.team {
            req.radio = team.outgoing(self.tick);
        }
        req
    }

    /// Sends the act, retrying while the sim hiccups. `None` when `stop`
    /// turned true first; an error (after a final flush) when the sim is lost.
    async fn act(
        &mut self,
        action: &Action,
        stop: &mut watch::Receiver<bool>,
    ) -> Result<Option<ActResponse>, RunError> {
        let req = self.act_request(action);
        // a realtime hold takes its length in world time
        let timeout =
            self.config.sim_timeout + Duration::from_secs_f32(self.period_s * req.hold as f32);
        let outcome = self
            .link
            .act_retrying(&req, timeout, self.config.sim_give_up, stop, &self.metrics)
            .await;
        match outcome {
            ActOutcome::Answer(resp) => Ok(Some(resp)),
            ActOutcome::Stopped => Ok(None),
            ActOutcome::Lost { secs, last } => {
                let replica_counts = self.uplink.with_outbox(|ob| ob.replica().counts());
                let unacked = self.uplink.shutdown_keep(self.config.final_flush).await;
                tracing::error!(unacked, "giving up on the sim");
                let summary = Box::new(self.summary(StopReason::SimLost, unacked, replica_counts));
                Err(RunError::SimLost {
                    url: self.link.url().to_string(),
                    secs,
                    last,
                    summary,
                })
            }
        }
    }

    /// Takes in the sim's answer; true when the sim is done.
    fn take_answer(&mut self, resp: ActResponse) -> bool {
        let m = &self.metrics;
        AgentMetrics::add(&m.collisions, resp.collisions.len() as u64);
        self.elapsed = u32::try_from(resp.tick.saturating_sub(self.tick)).unwrap_or(u32::MAX);
        self.tick = resp.tick;
        AgentMetrics::add(&m.ticks, u64::from(self.elapsed));
        self.scan = resp.scan;
        if let (Some(team), Some(inbox)) = (&mut self.team, resp.radio) {
            team.take_inbox(inbox);
            team.count_decision();
            self.uplink.queue_relay(team.take_new_from_peers());
            self.uplink.set_reachable(team.base_in_reach());
        }
        resp.done
    }

    /// The periodic metrics log line, every `log_every`.
    fn log_metrics_now_and_then(&mut self) {
        if self.last_log.elapsed() < self.config.log_every {
            return;
        }
        self.last_log = Instant::now();
        let s = self.metrics.snapshot(self.policy.name());
        tracing::info!(
            agent = self.agent,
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

    /// The end of a run: final flush, the replica file, the summary.
    async fn finish(mut self, stop: StopReason) -> Result<RunSummary, RunError> {
        let unacked = self.uplink.shutdown_keep(self.config.final_flush).await;
        if let Some(log) = self.observations_log.take() {
            log.close();
        }
        let replica_counts = self.uplink.with_outbox(|ob| ob.replica().counts());
        if let Some(path) = &self.config.replica_out {
            self.write_replica(path)?;
        }
        if let (Some(path), Some(team)) = (&self.config.team_out, &self.team) {
            write_json_file(path, &team.file())?;
        }
        if unacked > 0 {
            tracing::warn!(
                unacked,
                "observations left unacknowledged at exit (server unreachable)"
            );
        }
        Ok(self.summary(stop, unacked, replica_counts))
    }

    /// The `--replica-out` file ([`ReplicaFile`]).
    fn write_replica(&self, path: &Path) -> Result<(), RunError> {
        let file = self.uplink.with_outbox(|ob| ReplicaFile {
            agent: self.agent,
            simplices: ob.replica().simplices().to_vec(),
            version: ob.replica().version(),
        });
        write_replica_file(path, &file)
    }

    fn summary(&self, stop: StopReason, unacked: usize, replica_counts: [u64; 3]) -> RunSummary {
        let mut s = summary(
            stop,
            unacked,
            self.started,
            &self.metrics,
            self.policy.as_ref(),
            replica_counts,
        );
        s.team = self.team.as_ref().map(|team| {
            let [relayed, relay_refused, relay_skipped] = self.uplink.relay_counts();
            TeamSummary {
                relayed,
                relay_refused,
                relay_skipped,
                ..team.summary()
            }
        });
        s
    }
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
        event: SummaryEvent::AgentSummary,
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
        team: None,
    }
}
