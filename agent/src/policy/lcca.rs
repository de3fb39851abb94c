//! The LCCA-style frontier baseline (docs/design.md#9-baselines), robot side.
//!
//! Motion comes in segments `(radius, arc length, direction)` driven at full
//! forward speed with yaw rate `v / radius`. At the end of each segment the
//! robot makes one observation (so the observation count, the x-axis, counts
//! segments) and asks the server for its route (`POST /v1/lcca/plan` with the
//! landmarks in sight; the server splits the team's skeleton into
//! graph-Voronoi cells and answers the shortest skeleton path to the
//! least-observed landmark of this robot's cell).
//!
//! - The first [`WARMUP_SEGMENTS`] segments are random walks: radius uniform
//!   in `[5, 200]` m, arc length uniform in `[1, 100]` m, direction uniform
//!   over left / right / straight.
//! - Then the robot steers toward the farthest landmark of the route that it
//!   can see now (in line of sight): the direction is the sensor sector it
//!   lies in, straight ahead within +-[`STRAIGHT_SECTOR_DEG`] degrees, else
//!   left or right; no pose or range is used. A navigation segment is
//!   [`NAV_ARC_M`] m long with turning radius [`NAV_RADIUS_M`] m.
//! - A route of [`SHORT_ROUTE_HOPS`] hops or fewer, more than
//!   [`MAX_NAV_IN_A_ROW`] navigation segments in a row, no route landmark in
//!   sight, or a failed plan request (server unreachable) each give
//!   [`RANDOM_BURST`] random-walk segments.
//!
//! The plan request blocks the decision (at most [`PLAN_TIMEOUT`]); the
//! server's planner ([`super::lcca_http::HttpPlanner`]) runs it on a thread
//! of its own, so any runtime (or none) can drive the policy.

use std::time::Duration;

use rand::{Rng, SeedableRng};

use super::{Action, ActionMask, Policy, PolicyError, Registration, Sensed};

pub const WARMUP_SEGMENTS: u32 = 10;
pub const RANDOM_BURST: u32 = 10;
pub const SHORT_ROUTE_HOPS: usize = 10;
pub const MAX_NAV_IN_A_ROW: u32 = 10;
pub const STRAIGHT_SECTOR_DEG: f32 = 30.0;
pub const NAV_ARC_M: f32 = 10.0;
pub const NAV_RADIUS_M: f32 = 10.0;
pub const PLAN_TIMEOUT: Duration = Duration::from_secs(2);
/// The turn rate at rotate = 1, rad/s, and the world's drive, whose cruise
/// speed the segments are planned at (docs/design.md#3-world).
use lcx_proto::drive::{Drive, MAX_YAW_RATE};

/// `POST /v1/lcca/plan` body and answer (`docs/server-api.md`).
pub use lcx_proto::server_api::{Plan, PlanRequest};

/// Which way a segment bends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Turn {
    Left,
    Right,
    Straight,
}

/// One motion segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub radius_m: f32,
    pub arc_m: f32,
    pub turn: Turn,
    /// Navigation (toward the route) or random walk.
    pub navigating: bool,
}

impl Segment {
    /// The rotate command that gives yaw rate `speed / radius` (`speed`
    /// in m/s, the drive's cruise speed).
    pub fn rotate(&self, speed: f32) -> f32 {
        let yaw = speed / self.radius_m.max(1e-3);
        let r = (yaw / MAX_YAW_RATE).min(1.0);
        match self.turn {
            Turn::Left => r,
            Turn::Right => -r,
            Turn::Straight => 0.0,
        }
    }
    /// Decisions the segment lasts with decision period `period_s` at
    /// `speed` m/s.
    pub fn decisions(&self, period_s: f32, speed: f32) -> u32 {
        ((self.arc_m / speed.max(1e-3)) / period_s.max(1e-3))
            .round()
            .max(1.0) as u32
    }
}

/// The sector of a body-frame point.
pub fn sector(x: f32, y: f32) -> Turn {
    let bearing = y.atan2(x).to_degrees();
    if bearing.abs() <= STRAIGHT_SECTOR_DEG {
        Turn::Straight
    } else if bearing > 0.0 {
        Turn::Left
    } else {
        Turn::Right
    }
}

/// Where plans come from (the server, or a test double).
pub trait Planner: Send {
    fn plan(&mut self, agent: u64, visible: &[u32]) -> Result<Plan, PlanError>;
}

/// Why a plan request failed (the robot then random-walks).
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error(transparent)]
    Http(#[from] reqwest::Error),
    #[error("server answered {status}: {body}")]
    Status { status: u16, body: String },
    /// The answer could not be read within its size cap.
    #[error("cannot read the planner's answer")]
    Answer(#[from] crate::answer::AnswerError),
    #[error("cannot parse the planner's answer")]
    Parse(#[from] serde_json::Error),
    #[error("the planner thread has no runtime")]
    NoRuntime(#[source] std::sync::Arc<std::io::Error>),
    #[error("the planner thread is gone")]
    ThreadGone,
    #[error("no plan within {0:?}")]
    NoAnswer(Duration),
}

/// The LCCA baseline.
pub struct LccaPolicy {
    planner: Box<dyn Planner>,
    /// `--seed`; the stream is re-seeded with it plus the agent id at
    /// registration, so a run does not depend on which robot registered first.
    seed: u64,
    rng: rand::rngs::StdRng,
    agent: u64,
    period_s: f32,
    /// The speed segments are driven at: the world's drive's cruise speed.
    speed: f32,
    current: Option<(Segment, u32)>,
    segments: u64,
    random_left: u32,
    nav_in_row: u32,
    plan_failures: u64,
    plans: u64,
    nav_segments: u64,
    short_routes: u64,
    no_route_in_sight: u64,
    last: Option<Segment>,
}

impl LccaPolicy {
    pub fn new(planner: Box<dyn Planner>, seed: u64) -> Self {
        Self {
            planner,
            seed,
            rng: rand::rngs::StdRng::seed_from_u64(seed),
            agent: 0,
            period_s: lcx_proto::drive::DECISION_PERIOD_S,
            speed: Drive::default().cruise_speed(),
            current: None,
            segments: 0,
            random_left: WARMUP_SEGMENTS,
            nav_in_row: 0,
            plan_failures: 0,
            plans: 0,
            nav_segments: 0,
            short_routes: 0,
            no_route_in_sight: 0,
            last: None,
        }
    }

    /// Segments started so far.
    pub fn segments(&self) -> u64 {
        self.segments
    }
    /// Failed plan requests.
    pub fn plan_failures(&self) -> u64 {
        self.plan_failures
    }
    /// The segment being driven.
    pub fn last_segment(&self) -> Option<Segment> {
        self.last
    }

    fn random_segment(&mut self) -> Segment {
        let turn = match self.rng.random_range(0..3) {
            0 => Turn::Left,
            1 => Turn::Right,
            _ => Turn::Straight,
        };
        Segment {
            radius_m: self.rng.random_range(5.0..=200.0),
            arc_m: self.rng.random_range(1.0..=100.0),
            turn,
            navigating: false,
        }
    }

    fn next_segment(&mut self, sensed: &Sensed<'_>) -> Segment {
        if self.random_left > 0 {
            self.random_left -= 1;
            self.nav_in_row = 0;
            return self.random_segment();
        }
        let visible = sensed.scan.visible_ids();
        self.plans += 1;
        let nav = match self.planner.plan(self.agent, &visible) {
            Err(e) => {
                self.plan_failures += 1;
                tracing::debug!(
                    error = &e as &dyn std::error::Error,
                    "LCCA plan request failed; random walk"
                );
                None
            }
            Ok(plan) if plan.route.len() <= SHORT_ROUTE_HOPS + 1 => {
                self.short_routes += 1;
                None
            }
            Ok(_) if self.nav_in_row >= MAX_NAV_IN_A_ROW => None,
            Ok(plan) => {
                let target = plan.route.iter().rev().find_map(|id| {
                    sensed
                        .scan
                        .landmarks
                        .iter()
                        .find(|l| l.in_sight && l.id == *id)
                });
                if target.is_none() {
                    self.no_route_in_sight += 1;
                }
                target.map(|l| Segment {
                    radius_m: NAV_RADIUS_M,
                    arc_m: NAV_ARC_M,
                    turn: sector(l.x, l.y),
                    navigating: true,
                })
            }
        };
        match nav {
            Some(s) => {
                self.nav_in_row += 1;
                self.nav_segments += 1;
                s
            }
            None => {
                self.random_left = RANDOM_BURST - 1;
                self.nav_in_row = 0;
                self.random_segment()
            }
        }
    }
}

impl Policy for LccaPolicy {
    fn plans_on_the_server(&self) -> bool {
        true
    }

    fn name(&self) -> &str {
        "lcca"
    }

    fn on_registered(&mut self, reg: &Registration) {
        self.agent = reg.agent;
        self.rng = rand::rngs::StdRng::seed_from_u64(self.seed.wrapping_add(reg.agent));
        if reg.decision_period_s > 0.0 {
            self.period_s = reg.decision_period_s;
        }
        self.speed = reg.drive.cruise_speed();
    }

    fn stats(&self) -> serde_json::Value {
        serde_json::json!({
            "segments": self.segments,
            "navigation_segments": self.nav_segments,
            "plans": self.plans,
            "plan_failures": self.plan_failures,
            "short_routes": self.short_routes,
            "no_route_landmark_in_sight": self.no_route_in_sight,
        })
    }

    fn decide(&mut self, sensed: &Sensed<'_>, mask: ActionMask) -> Result<Action, PolicyError> {
        // `current` holds the segment and its ticks not yet driven; the ticks
        // since the previous decision were driven on it
        let (seg, left) = match self.current {
            Some((seg, left)) if left > sensed.elapsed => (seg, left - sensed.elapsed),
            prev => {
                // a segment ended (or this is the first decision): observe, then plan the next
                let observe = prev.is_some() && mask.observe_allowed;
                let seg = self.next_segment(sensed);
                self.segments += 1;
                self.last = Some(seg);
                let left = seg.decisions(self.period_s, self.speed).max(1);
                self.current = Some((seg, left));
                // the whole segment is one open-loop command: one hold
                return Ok(Action {
                    forward: 1.0,
                    right: 0.0,
                    rotate: seg.rotate(self.speed),
                    observe,
                    hold: left,
                    ..Action::default()
                });
            }
        };
        self.current = Some((seg, left));
        Ok(Action {
            forward: 1.0,
            right: 0.0,
            rotate: seg.rotate(self.speed),
            observe: false,
            hold: left,
            ..Action::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcx_proto::sensor::{OBS_LEN, Scan, ScanLandmark};

    /// Answers every request with the plan, or fails when it has none.
    struct Fixed(Option<Plan>, Vec<Vec<u32>>);
    impl Planner for Fixed {
        fn plan(&mut self, _agent: u64, visible: &[u32]) -> Result<Plan, PlanError> {
            self.1.push(visible.to_vec());
            self.0.clone().ok_or(PlanError::ThreadGone)
        }
    }

    fn scan() -> Scan {
        Scan {
            landmarks: vec![
                ScanLandmark {
                    id: 5,
                    x: 10.0,
                    y: 1.0,
                    in_sight: true,
                },
                ScanLandmark {
                    id: 6,
                    x: 1.0,
                    y: 8.0,
                    in_sight: true,
                },
                ScanLandmark {
                    id: 7,
                    x: -3.0,
                    y: -8.0,
                    in_sight: false,
                },
            ],
            ..Default::default()
        }
    }

    fn drive(p: &mut LccaPolicy, n: usize) -> Vec<Action> {
        let obs = [0.0f32; OBS_LEN];
        let scan = scan();
        (0..n)
            .map(|_| {
                p.decide(
                    &Sensed {
                        obs: &obs,
                        scan: &scan,
                        undetected_in_sight: 0,
                        elapsed: 1,
                    },
                    ActionMask::default(),
                )
                .unwrap()
            })
            .collect()
    }

    #[test]
    fn segments_geometry() {
        let s = Segment {
            radius_m: 10.0,
            arc_m: 10.0,
            turn: Turn::Left,
            navigating: true,
        };
        assert!((s.rotate(2.0) - 0.2 / MAX_YAW_RATE).abs() < 1e-6);
        assert_eq!(s.decisions(0.1, 2.0), 50);
        // at the Unity drive's ~33 m/s the same 10 m arc lasts 3 decisions
        assert_eq!(s.decisions(0.1, Drive::Unity.cruise_speed()), 3);
        assert_eq!(
            Segment {
                turn: Turn::Right,
                ..s
            }
            .rotate(2.0),
            -s.rotate(2.0)
        );
        assert_eq!(sector(10.0, 1.0), Turn::Straight);
        assert_eq!(sector(1.0, 8.0), Turn::Left);
        assert_eq!(sector(-3.0, -8.0), Turn::Right);
    }

    #[test]
    fn one_observation_per_segment_and_random_warmup() {
        let plan = Plan {
            goal: Some(6),
            route: (0..12).chain([6]).collect(),
            cell_size: 20,
        };
        let mut p = LccaPolicy::new(Box::new(Fixed(Some(plan), vec![])), 1);
        p.on_registered(&Registration::bounded(3, 0.1));
        let actions = drive(&mut p, 20_000);
        let observations = actions.iter().filter(|a| a.observe).count() as u64;
        assert!(actions.iter().all(|a| a.forward == 1.0));
        // every segment but the first ended in one observation
        assert_eq!(observations, p.segments() - 1);
        assert!(p.segments() > WARMUP_SEGMENTS as u64 + 5);
    }

    #[test]
    fn navigates_toward_the_farthest_route_landmark_in_sight() {
        // route ... 5 ... 6 (6 farther along, in sight to the left), > 10 hops
        let route: Vec<u32> = [100, 101, 102, 103, 104, 5, 105, 106, 107, 108, 109, 6, 7].into();
        let planner = Fixed(
            Some(Plan {
                goal: Some(7),
                route,
                cell_size: 30,
            }),
            vec![],
        );
        let mut p = LccaPolicy::new(Box::new(planner), 1);
        p.on_registered(&Registration::bounded(0, 0.1));
        p.random_left = 0;
        drive(&mut p, 1);
        let s = p.last_segment().unwrap();
        // 7 is not in sight; 6 is the farthest in sight, to the left
        assert!(s.navigating);
        assert_eq!(s.turn, Turn::Left);
    }

    #[test]
    fn short_routes_and_failures_give_random_bursts() {
        let mut p = LccaPolicy::new(
            Box::new(Fixed(
                Some(Plan {
                    goal: Some(5),
                    route: vec![6, 5],
                    cell_size: 2,
                }),
                vec![],
            )),
            1,
        );
        p.random_left = 0;
        drive(&mut p, 1);
        assert!(!p.last_segment().unwrap().navigating);
        assert_eq!(p.random_left, RANDOM_BURST - 1);
        let mut p = LccaPolicy::new(Box::new(Fixed(None, vec![])), 1);
        p.random_left = 0;
        drive(&mut p, 1);
        assert_eq!(p.plan_failures(), 1);
        assert!(!p.last_segment().unwrap().navigating);
    }

    #[test]
    fn at_most_ten_navigation_segments_in_a_row() {
        let route: Vec<u32> = (200..215).chain([6]).collect();
        let mut p = LccaPolicy::new(
            Box::new(Fixed(
                Some(Plan {
                    goal: Some(6),
                    route,
                    cell_size: 30,
                }),
                vec![],
            )),
            1,
        );
        p.random_left = 0;
        let obs = [0.0f32; OBS_LEN];
        let scan = scan();
        let mut kinds = Vec::new();
        for _ in 0..(MAX_NAV_IN_A_ROW as usize + 2) {
            // force a segment end on every decision
            p.current = None;
            p.decide(
                &Sensed {
                    obs: &obs,
                    scan: &scan,
                    undetected_in_sight: 0,
                    elapsed: 1,
                },
                ActionMask::default(),
            )
            .unwrap();
            kinds.push(p.last_segment().unwrap().navigating);
        }
        assert!(kinds[..MAX_NAV_IN_A_ROW as usize].iter().all(|n| *n));
        assert!(!kinds[MAX_NAV_IN_A_ROW as usize]);
    }

    /// Per-tick commands and observation ticks of a policy driven for `ticks`
    /// ticks, deciding at every tick (`holds == false`) or following its holds.
    fn commands(p: &mut LccaPolicy, ticks: u32, holds: bool) -> (Vec<[f32; 3]>, Vec<u32>, u32) {
        let obs = [0.0f32; OBS_LEN];
        let scan = scan();
        let (mut cmds, mut observed, mut decisions) = (Vec::new(), Vec::new(), 0);
        let mut elapsed = 0;
        while (cmds.len() as u32) < ticks {
            let a = p
                .decide(
                    &Sensed {
                        obs: &obs,
                        scan: &scan,
                        undetected_in_sight: 0,
                        elapsed,
                    },
                    ActionMask::default(),
                )
                .unwrap();
            decisions += 1;
            if a.observe {
                observed.push(cmds.len() as u32);
            }
            let n = if holds { a.hold.max(1) } else { 1 };
            cmds.extend(std::iter::repeat_n(a.command(), n as usize));
            elapsed = n;
        }
        cmds.truncate(ticks as usize);
        observed.retain(|t| *t < ticks);
        (cmds, observed, decisions)
    }

    #[test]
    fn holding_segments_drives_exactly_what_deciding_every_tick_does() {
        let plan = || Plan {
            goal: Some(6),
            route: (0..12).chain([6]).collect(),
            cell_size: 20,
        };
        let mut every = LccaPolicy::new(Box::new(Fixed(Some(plan()), vec![])), 4);
        let mut held = LccaPolicy::new(Box::new(Fixed(Some(plan()), vec![])), 4);
        let (c1, o1, d1) = commands(&mut every, 30_000, false);
        let (c2, o2, d2) = commands(&mut held, 30_000, true);
        assert_eq!(c1, c2, "same command at every tick");
        assert_eq!(o1, o2, "same observation ticks");
        assert!(o1.len() > 50);
        assert_eq!(d1, 30_000);
        assert!(
            d2 <= o2.len() as u32 + 2,
            "one decision per segment with holds, got {d2} for {} segments",
            o2.len()
        );
    }
}
