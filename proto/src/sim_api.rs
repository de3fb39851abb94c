//! Wire types of the sim server (`lcx-sim serve`). All bodies are JSON.
//!
//! - `POST /v1/register`: [`RegisterRequest`] -> [`RegisterResponse`]
//! - `POST /v1/act`: [`ActRequest`] -> [`ActResponse`]
//! - `GET /v1/stream`: a WebSocket carrying the same exchange as `act`, one
//!   [`ActRequest`] text message answered by one [`ActResponse`] (or a
//!   [`StreamError`]) text message, in order, on one kept-open connection
//! - `GET /world`: [`WorldState`] (ground truth, for viewers and benchmarks only)
//! - `GET /healthz`: [`Health`]
//! - any error: a 4xx/5xx status with [`ErrorBody`] (`{"error": "..."}`)
//!
//! Requests reject unknown fields.

use serde::{Deserialize, Serialize};

use crate::drive::Drive;
use crate::grid_sensor::EncoderLayout;
use crate::radio::RadioSettings;
use crate::sensor::Scan;
use crate::team::TeamMessage;

/// A planar pose: position in metres, heading in radians (counter-clockwise
/// from +x, seen from above).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub x: f32,
    pub y: f32,
    pub theta: f32,
}

/// Axis-aligned rectangle `[x_min, x_max] x [y_min, y_max]`, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rect {
    pub x_min: f32,
    pub y_min: f32,
    pub x_max: f32,
    pub y_max: f32,
}

impl Rect {
    pub fn width(&self) -> f32 {
        self.x_max - self.x_min
    }
    pub fn height(&self) -> f32 {
        self.y_max - self.y_min
    }
    pub fn area(&self) -> f32 {
        self.width() * self.height()
    }
    /// Closed containment.
    pub fn contains(&self, x: f32, y: f32) -> bool {
        x >= self.x_min && x <= self.x_max && y >= self.y_min && y <= self.y_max
    }
}

/// A landmark of the ground truth (map file and `/world`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarkInfo {
    pub id: u32,
    pub x: f32,
    pub y: f32,
    /// Destroyed landmarks are invisible to sensors.
    pub destroyed: bool,
}

/// `POST /v1/register` body. `{}` is valid.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegisterRequest {
    /// Free-form label for logs and `/world`.
    #[serde(default)]
    pub name: Option<String>,
    /// Answer in id order (lockstep; see [`ActRequest::in_turn`]): the
    /// registration answer waits until every lower-id agent due at the
    /// current tick has acted for it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub in_turn: bool,
}

/// `POST /v1/register` answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegisterResponse {
    /// The id to send with every action.
    pub agent: u32,
    /// Where the robot starts (the only time a pose is given out; a real robot
    /// knows where it was put down).
    pub start: Pose,
    /// The first scan, taken at `tick`.
    pub scan: Scan,
    /// Current decision tick of the world.
    pub tick: u64,
    /// Physics steps per decision.
    pub decision_steps: u32,
    /// Physics step, seconds.
    pub dt: f32,
    /// `"lockstep"` or `"realtime"`.
    pub clock: String,
    /// How actions move robots in this world (an LCCA robot plans its
    /// segments at this drive's speed).
    pub drive: Drive,
    /// The grid layout the policy's observation must use in this world
    /// (the scan reaches as far as it needs).
    pub encoder: EncoderLayout,
    /// Present when the world runs `--comms radio`: what this robot's
    /// radio may send. Its answers then carry a [`RadioInbox`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radio: Option<RadioLink>,
}

/// A robot's radio as the sim lends it (`--comms radio`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioLink {
    /// Bytes the robot may send per tick (the JSON of its messages).
    pub bytes_per_tick: u32,
    /// Ticks of unspent budget it may save up over a hold.
    pub burst_ticks: u32,
}

/// Most radio messages one act may carry.
pub const MAX_RADIO_MESSAGES: usize = 8;
/// Most bytes (JSON) of one radio message.
pub const MAX_RADIO_MESSAGE_BYTES: usize = 16 * 1024;
/// Most frames a robot's inbox keeps between two of its answers (a robot
/// on a long hold loses the oldest past this).
pub const MAX_INBOX_FRAMES: usize = 256;

/// One frame heard on the radio.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioFrame {
    /// The sim id of the robot that sent it.
    pub from: u32,
    /// The tick it was sent at.
    pub tick: u64,
    pub message: TeamMessage,
}

/// What a robot's radio tells it, in each answer of a `--comms radio`
/// world. Never a position.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioInbox {
    /// The peers (sim ids) this robot hears at the answer's tick, in order.
    pub heard: Vec<u32>,
    /// The base station (the server) is in reach at the answer's tick.
    pub base: bool,
    /// Frames that arrived since the previous answer, in the order sent
    /// (tick, sender, place in the act).
    pub frames: Vec<RadioFrame>,
    /// Bytes of budget this robot may spend with its next act.
    pub budget: u32,
    /// This robot's messages the sim did not send since the previous
    /// answer: over the budget, too large or too many in one act.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub refused: u32,
    /// Frames to this robot dropped since the previous answer because
    /// its inbox was full ([`MAX_INBOX_FRAMES`]).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub overflowed: u32,
}

fn is_zero(v: &u32) -> bool {
    *v == 0
}

/// Longest hold one `act` may ask for, in decision ticks (1000 s of world time).
pub const MAX_HOLD_TICKS: u32 = 10_000;
/// Most words of [`ActRequest::known_landmarks`] (ids below 2^21).
pub const MAX_KNOWN_WORDS: usize = 1 << 16;

/// `POST /v1/act` body: the action to hold until the agent's next decision.
///
/// By default the next decision is at the next tick. A policy whose action
/// does not depend on what it senses meanwhile (an LCCA segment, a straight
/// wander) asks to `hold` it for several ticks instead, optionally ending early
/// on a `wake` condition: the physics is the same as acting at every tick with
/// the same action, but it costs one request instead of `hold`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActRequest {
    pub agent: u32,
    /// `[forward, right, rotate]`, each clamped to `[-1, 1]` by the server;
    /// scaled by 2 m/s, 2 m/s and 5 pi / 3 rad/s. rotate > 0 turns
    /// counter-clockwise; right > 0 moves to the robot's right.
    pub action: [f32; 3],
    /// Decision ticks to hold the action, `1..=MAX_HOLD_TICKS`; the answer
    /// comes when they have passed (or a `wake` condition ended the hold).
    #[serde(default = "one_tick", skip_serializing_if = "is_one")]
    pub hold: u32,
    /// Conditions that end a hold early, checked at every tick of it.
    #[serde(default, skip_serializing_if = "WakeOn::is_never")]
    pub wake: WakeOn,
    /// Landmarks the agent already knows, as a bitset (bit `id % 32` of word
    /// `id / 32`): `wake.landmark_enters_range` ignores them, so a robot that
    /// only cares about new landmarks is not woken by every known one it passes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub known_landmarks: Vec<u32>,
    /// Lockstep only: answer this agent in id order within its next tick,
    /// once every live lower-id agent due at that tick has acted for it.
    /// An agent that also settles its server exchanges before acting then
    /// decides on a state no timing can change, so a run is a function of
    /// its seed. Off by default, so one client may drive several agents
    /// with concurrent acts (an ordered answer would wait for the next act
    /// of a lower agent, which such a client sends only after every answer).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub in_turn: bool,
    /// Messages to broadcast on the radio (`--comms radio` only): they
    /// leave at this tick and reach the robots in range in their next
    /// answers, within the sender's budget ([`RadioInbox::budget`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub radio: Vec<TeamMessage>,
}

/// Sets bit `id` of a [`ActRequest::known_landmarks`] bitset, growing it.
pub fn bitset_insert(bits: &mut Vec<u32>, id: u32) {
    let w = (id / 32) as usize;
    if bits.len() <= w {
        bits.resize(w + 1, 0);
    }
    bits[w] |= 1 << (id % 32);
}

/// Whether bit `id` of a bitset is set (false past its end).
pub fn bitset_contains(bits: &[u32], id: u32) -> bool {
    bits.get((id / 32) as usize)
        .is_some_and(|w| w & (1 << (id % 32)) != 0)
}

fn one_tick() -> u32 {
    1
}

fn is_one(v: &u32) -> bool {
    *v == 1
}

impl ActRequest {
    /// Act for one tick (the plain lockstep step).
    pub fn new(agent: u32, action: [f32; 3]) -> Self {
        ActRequest {
            agent,
            action,
            hold: 1,
            wake: WakeOn::default(),
            known_landmarks: Vec::new(),
            in_turn: false,
            radio: Vec::new(),
        }
    }
}

/// Conditions that end a hold before its last tick (all off by default).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WakeOn {
    /// A live landmark comes within sensor range that was not within range
    /// when the hold began and is not in `known_landmarks` (line of sight not
    /// required, as on the grid).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub landmark_enters_range: bool,
    /// An obstacle or wall comes within this distance of the agent's centre, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obstacle_within_m: Option<f32>,
    /// `--comms radio`: a frame arrives, or the peers heard or the base's
    /// reach change.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub radio_change: bool,
}

impl WakeOn {
    /// No condition set: the hold runs its full length.
    pub fn is_never(&self) -> bool {
        !self.landmark_enters_range && self.obstacle_within_m.is_none() && !self.radio_change
    }
}

/// What a contact was with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "with", content = "id")]
pub enum ContactWith {
    Obstacle,
    Wall,
    /// Another agent (its id).
    Agent(u32),
}

/// A contact that started (a new contact: the -5 penalty of docs/design.md#7-reward).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CollisionEvent {
    /// Physics step (not decision tick) at which the contact started.
    pub step: u64,
    #[serde(flatten)]
    pub with: ContactWith,
}

/// `POST /v1/act` answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActResponse {
    /// Decision tick of `scan`.
    pub tick: u64,
    /// The scan after the world advanced.
    pub scan: Scan,
    /// Contacts of this agent that started since its previous decision.
    pub collisions: Vec<CollisionEvent>,
    /// The world is finished (tick limit reached); further actions are refused.
    pub done: bool,
    /// `--comms radio` only: what the robot's radio heard.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radio: Option<RadioInbox>,
}

/// One agent in `/world`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    pub id: u32,
    pub name: Option<String>,
    pub pose: Pose,
    /// Body-frame command being applied `[forward, right, rotate]`.
    pub action: [f32; 3],
    /// False once the agent missed the lockstep timeout (until it acts again).
    pub live: bool,
    /// Contacts started so far.
    pub collisions: u64,
}

/// `GET /world`: ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldState {
    pub tick: u64,
    /// Physics steps taken.
    pub step: u64,
    /// The world reached its tick limit.
    pub done: bool,
    pub clock: String,
    /// The world's drive and encoder layout (see [`RegisterResponse`]).
    pub drive: Drive,
    pub encoder: EncoderLayout,
    pub arena: Rect,
    pub seed: u64,
    pub agents: Vec<AgentState>,
    pub landmarks: Vec<LandmarkInfo>,
    pub obstacles: Vec<Rect>,
    /// `--comms radio` only: the radio's settings, who reaches whom now
    /// and what it carried so far.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radio: Option<RadioState>,
}

/// The radio in `/world` (ground truth, `--comms radio`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RadioState {
    pub settings: RadioSettings,
    /// Pairs of live agents `[a, b]`, `a < b`, in reach of each other at
    /// the world's tick, in order.
    pub links: Vec<[u32; 2]>,
    /// Live agents that reach the base station at the world's tick, in order.
    pub base_reach: Vec<u32>,
    pub counters: RadioCounters,
}

/// What the radio carried since the world began.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RadioCounters {
    /// Messages the sim took from acts and sent, and their bytes (JSON).
    pub sent_messages: u64,
    pub sent_bytes: u64,
    /// Frames that reached a receiver's inbox, and their bytes (each
    /// receiver counts its copy).
    pub delivered_frames: u64,
    pub delivered_bytes: u64,
    /// Frames to a receiver in reach that the loss model dropped.
    pub lost_frames: u64,
    /// Messages refused for the sender's budget.
    pub refused_messages: u64,
    /// Frames dropped from a full inbox (the oldest first).
    pub overflowed_frames: u64,
    /// Times a pair of live agents came into reach of each other (seen at
    /// the ticks the sim looked at reach: those with an answer, a frame in
    /// flight or a `radio_change` hold).
    pub contacts: u64,
}

/// How the sim's world advances (`lcx-sim serve --clock`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// One decision tick when every live agent has acted (with a timeout so a
    /// dead agent cannot stall it): as fast as the CPUs allow, reproducible.
    Lockstep,
    /// Fixed 50 Hz physics; an agent that is late misses ticks.
    Realtime,
}

impl Clock {
    pub fn as_str(&self) -> &'static str {
        match self {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        }
    }
}

impl std::fmt::Display for Clock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A clock name that is neither `lockstep` nor `realtime`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown clock `{0}` (expected lockstep or realtime)")]
pub struct UnknownClock(pub String);

impl std::str::FromStr for Clock {
    type Err = UnknownClock;

    fn from_str(s: &str) -> Result<Self, UnknownClock> {
        match s.trim().to_ascii_lowercase().as_str() {
            "lockstep" => Ok(Clock::Lockstep),
            "realtime" => Ok(Clock::Realtime),
            _ => Err(UnknownClock(s.to_owned())),
        }
    }
}

/// `GET /healthz`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Health {
    pub status: String,
    pub tick: u64,
    pub agents: usize,
}

/// Every error answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorBody {
    pub error: String,
}

/// Path of the WebSocket act stream.
pub const STREAM_PATH: &str = "/v1/stream";

/// Read buffer of either end of the act stream, bytes. A scan answer is a
/// few KiB; longer messages take more reads. (WebSocket libraries zero their
/// read buffer before each read, so the usual 128 KiB cost a memset of
/// 128 KiB per message.)
pub const STREAM_READ_BUFFER: usize = 16 * 1024;

/// An error answer on the act stream: what `POST /v1/act` would have
/// answered, with its HTTP status. The connection stays open.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamError {
    /// The HTTP status `POST /v1/act` gives the same request (422, 404, 409, 400).
    pub status: u16,
    pub error: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_reject_unknown_fields() {
        assert!(serde_json::from_str::<RegisterRequest>("{}").is_ok());
        assert!(serde_json::from_str::<RegisterRequest>(r#"{"name":"a"}"#).is_ok());
        assert!(serde_json::from_str::<RegisterRequest>(r#"{"nam":"a"}"#).is_err());
        assert!(serde_json::from_str::<ActRequest>(r#"{"agent":1,"action":[0,0,0]}"#).is_ok());
        assert!(serde_json::from_str::<ActRequest>(r#"{"agent":1,"action":[0,0]}"#).is_err());
        assert!(
            serde_json::from_str::<ActRequest>(r#"{"agent":1,"action":[0,0,0],"x":1}"#).is_err()
        );
        assert!(
            serde_json::from_str::<ActRequest>(r#"{"agent":1,"action":[0,0,0],"wake":{"x":1}}"#)
                .is_err()
        );
    }

    #[test]
    fn act_hold_defaults_and_round_trip() {
        let plain: ActRequest = serde_json::from_str(r#"{"agent":1,"action":[0,0,0]}"#).unwrap();
        assert_eq!(plain, ActRequest::new(1, [0.0; 3]));
        assert_eq!(
            serde_json::to_string(&plain).unwrap(),
            r#"{"agent":1,"action":[0.0,0.0,0.0]}"#
        );
        let held = ActRequest {
            hold: 40,
            wake: WakeOn {
                landmark_enters_range: true,
                obstacle_within_m: Some(4.5),
                radio_change: false,
            },
            ..ActRequest::new(2, [1.0, 0.0, 0.5])
        };
        let s = serde_json::to_string(&held).unwrap();
        assert_eq!(serde_json::from_str::<ActRequest>(&s).unwrap(), held);
        assert!(s.contains(r#""hold":40"#), "{s}");
        let mut bits = Vec::new();
        for id in [0, 31, 32, 700] {
            bitset_insert(&mut bits, id);
        }
        assert_eq!(bits.len(), 22);
        assert!([0, 31, 32, 700].iter().all(|&i| bitset_contains(&bits, i)));
        assert!(
            ![1, 33, 699, 701, 100_000]
                .iter()
                .any(|&i| bitset_contains(&bits, i))
        );
    }

    #[test]
    fn collision_json_shape() {
        let e = CollisionEvent {
            step: 3,
            with: ContactWith::Agent(2),
        };
        assert_eq!(
            serde_json::to_string(&e).unwrap(),
            r#"{"step":3,"with":"agent","id":2}"#
        );
        let e = CollisionEvent {
            step: 3,
            with: ContactWith::Wall,
        };
        let s = serde_json::to_string(&e).unwrap();
        assert_eq!(s, r#"{"step":3,"with":"wall"}"#);
        assert_eq!(serde_json::from_str::<CollisionEvent>(&s).unwrap(), e);
    }
}
