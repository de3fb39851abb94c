//! The greedy baseline (docs/design.md#9-baselines).

use lcx_proto::sensor::{CH_OBSTACLE, CH_UNDETECTED, GRID};
use rand::{Rng, SeedableRng};

use super::{Action, ActionMask, Policy, PolicyError, Registration, Sensed, WakeOn};
use lcx_proto::grid_sensor::EncoderLayout;

/// Greedy baseline (docs/design.md#9-baselines): drive toward the nearest undetected landmark on
/// the grid (channel 0), observe only when an undetected landmark is in line
/// of sight. With none on the grid it wanders: straight ahead, a random turn
/// now and then (1% per decision), turning on the spot while an obstacle
/// blocks the way ahead. Obstacles close by push it away in every case.
///
/// A chase that has not led to an observation within [`GREEDY_CHASE_LIMIT`]
/// decisions (the landmark is on the grid but behind an obstacle, so pushing
/// at it only presses the robot against the obstacle) is given up: the robot
/// wanders for [`GREEDY_GIVE_UP_TICKS`] decisions ignoring the grid's targets.
///
/// A wander leg (straight or turning, nothing within [`GREEDY_WAKE_OBSTACLE_M`])
/// is sent as one hold that a landmark entering sensor range or an obstacle
/// coming close ends early, because until then every decision would repeat
/// the same command; the random turn is drawn up front with the same
/// distribution as a per-decision coin.
pub struct GreedyPolicy {
    /// `--seed`; the stream is re-seeded with it plus the agent id at
    /// registration, so a run does not depend on which robot registered first.
    seed: u64,
    rng: rand::rngs::StdRng,
    /// Direction of the current or last turn: +1 counter-clockwise, -1 clockwise.
    turn: f32,
    /// Decisions left in the current wander turn.
    turning: u32,
    /// Decisions of straight wander left before the next random turn (0 = draw anew).
    straight: u32,
    /// Which wander counter the previous command consumed.
    last: WanderLeg,
    /// Decisions spent chasing since the last observation.
    chasing: u32,
    /// Ticks left of wandering after a chase was given up.
    given_up: u32,
    /// Chases given up so far (for the exit summary).
    chases_given_up: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum WanderLeg {
    None,
    Straight,
    Turning,
}

/// Chance per decision that a straight wander turns (about every 10 s).
const GREEDY_TURN_CHANCE: f64 = 0.01;
/// Obstacle cells within this distance (cell centre) push the greedy robot away.
pub const GREEDY_REPEL_M: f32 = 4.0;
/// A wander hold ends when an obstacle comes this close: the repulsion radius
/// plus half a cell diagonal, so no obstacle cell within [`GREEDY_REPEL_M`] is missed.
pub const GREEDY_WAKE_OBSTACLE_M: f32 = 5.0;
/// Decisions a chase may last without an observation (10 s: 20 m of driving,
/// more than the way to anything on the 15 m grid).
pub const GREEDY_CHASE_LIMIT: u32 = 100;
/// Decisions of wander after a chase was given up.
pub const GREEDY_GIVE_UP_TICKS: u32 = 100;

impl GreedyPolicy {
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            rng: rand::rngs::StdRng::seed_from_u64(seed),
            turn: 1.0,
            turning: 0,
            straight: 0,
            last: WanderLeg::None,
            chasing: 0,
            given_up: 0,
            chases_given_up: 0,
        }
    }

    /// Decisions until the per-decision coin first comes up (>= 1).
    fn draw_straight_run(&mut self) -> u32 {
        let mut n = 1;
        while n < lcx_proto::sim_api::MAX_HOLD_TICKS && !self.rng.random_bool(GREEDY_TURN_CHANCE) {
            n += 1;
        }
        n
    }
}

/// Body-frame centre `(x forward, y left)` of grid cell `(row, col)`.
#[inline]
pub fn cell_centre(row: usize, col: usize) -> (f32, f32) {
    let half = GRID as f32 / 2.0;
    (half - 0.5 - row as f32, half - 0.5 - col as f32)
}

/// What one pass over the grid finds.
struct GridView {
    /// Nearest undetected landmark: body-frame `(x, y, squared distance)`.
    target: Option<(f32, f32, f32)>,
    /// Sum of the obstacle cells' pushes within [`GREEDY_REPEL_M`].
    repel: (f32, f32),
    /// Some obstacle cell within [`GREEDY_REPEL_M`].
    near_obstacle: bool,
    /// An obstacle cell in the corridor straight ahead, within [`GREEDY_REPEL_M`].
    blocked_ahead: bool,
}

impl GridView {
    /// Reads the undetected-landmark and obstacle channels of the grid.
    fn read(obs: &[f32]) -> Self {
        let cells = GRID * GRID;
        let mut view = GridView {
            target: None,
            repel: (0.0, 0.0),
            near_obstacle: false,
            blocked_ahead: false,
        };
        for row in 0..GRID {
            for col in 0..GRID {
                let i = row * GRID + col;
                let (x, y) = cell_centre(row, col);
                let d2 = x * x + y * y;
                if obs[CH_UNDETECTED * cells + i] > 0.5 && view.target.is_none_or(|t| d2 < t.2) {
                    view.target = Some((x, y, d2));
                }
                if obs[CH_OBSTACLE * cells + i] > 0.5 && d2 < GREEDY_REPEL_M * GREEDY_REPEL_M {
                    view.near_obstacle = true;
                    let d = d2.sqrt().max(0.3);
                    view.repel.0 -= x / (d * d * d);
                    view.repel.1 -= y / (d * d * d);
                    if x > 0.0 && x < GREEDY_REPEL_M && y.abs() < 2.0 {
                        view.blocked_ahead = true;
                    }
                }
            }
        }
        view
    }
}

/// A motion command before the obstacle push: body-frame `(forward, left)`,
/// turn rate, and the ticks it may be held.
struct Steer {
    fwd: f32,
    left: f32,
    rotate: f32,
    hold: u32,
}

impl GreedyPolicy {
    /// Counts the ticks since the previous decision off the wander leg that
    /// drove them; a straight leg that ran out starts a random turn.
    fn advance_wander(&mut self, elapsed: u32) {
        match self.last {
            WanderLeg::Straight => {
                self.straight = self.straight.saturating_sub(elapsed);
                if self.straight == 0 {
                    // the coin came up: a random turn of 15 degrees a decision
                    // (0.5 x 300 deg/s for 0.1 s), 2 to 12 decisions long
                    self.turn = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    self.turning = self.rng.random_range(2..=12);
                }
            }
            WanderLeg::Turning => self.turning = self.turning.saturating_sub(elapsed),
            WanderLeg::None => {}
        }
        self.last = WanderLeg::None;
        self.given_up = self.given_up.saturating_sub(elapsed);
    }

    /// Counts a decision spent chasing `has_target` without observing, and
    /// gives the chase up after [`GREEDY_CHASE_LIMIT`] of them. Returns
    /// whether the grid's targets are ignored now.
    fn track_chase(&mut self, observe: bool, has_target: bool) -> bool {
        if observe || !has_target {
            self.chasing = 0;
        } else if self.given_up == 0 {
            self.chasing += 1;
            if self.chasing > GREEDY_CHASE_LIMIT {
                self.chasing = 0;
                self.given_up = GREEDY_GIVE_UP_TICKS;
                self.chases_given_up += 1;
            }
        }
        self.given_up > 0
    }

    /// Holonomic chase: move straight at the target and turn to face it.
    fn chase((x, y, d2): (f32, f32, f32)) -> Steer {
        let d = d2.sqrt().max(1e-3);
        Steer {
            fwd: x / d,
            left: y / d,
            rotate: (y.atan2(x) / std::f32::consts::PI * 2.0).clamp(-1.0, 1.0),
            hold: 1,
        }
    }

    /// Wander: straight ahead (held for the straight run), a random turn in
    /// progress (held for its length), or turning on the spot while blocked.
    fn wander(&mut self, blocked_ahead: bool) -> Steer {
        let mut steer = Steer {
            fwd: 1.0,
            left: 0.0,
            rotate: 0.0,
            hold: 1,
        };
        if blocked_ahead {
            steer.fwd = 0.0;
            steer.rotate = self.turn;
            self.turning = 0;
        } else if self.turning > 0 {
            steer.rotate = 0.5 * self.turn;
            self.last = WanderLeg::Turning;
            steer.hold = self.turning;
        } else {
            if self.straight == 0 {
                self.straight = self.draw_straight_run();
            }
            self.last = WanderLeg::Straight;
            steer.hold = self.straight;
        }
        steer
    }

    /// The hold and its wake conditions: a hold only while the command
    /// cannot change (nothing to chase, nothing to avoid, no observation),
    /// and no longer than a given-up chase's wander.
    fn hold_and_wake(&self, hold: u32, near_obstacle: bool, observe: bool) -> (u32, WakeOn) {
        let mut hold = if near_obstacle || observe { 1 } else { hold };
        if self.given_up > 0 {
            // decide again when the grid's targets count again
            hold = hold.min(self.given_up);
        }
        let wake = if hold > 1 {
            WakeOn {
                landmark_enters_range: self.given_up == 0,
                obstacle_within_m: Some(GREEDY_WAKE_OBSTACLE_M),
                radio_change: false,
            }
        } else {
            WakeOn::default()
        };
        (hold, wake)
    }
}

/// Adds the obstacle push to `(fwd, left)` and scales the sum back to length 1.
fn push_away(fwd: f32, left: f32, (rx, ry): (f32, f32)) -> (f32, f32) {
    let (mut fwd, mut left) = (fwd + 2.0 * rx, left + 2.0 * ry);
    let n = (fwd * fwd + left * left).sqrt();
    if n > 1.0 {
        fwd /= n;
        left /= n;
    }
    (fwd, left)
}

impl Policy for GreedyPolicy {
    fn name(&self) -> &str {
        "greedy"
    }

    fn stats(&self) -> serde_json::Value {
        serde_json::json!({ "chases_given_up": self.chases_given_up })
    }

    fn on_registered(&mut self, reg: &Registration) {
        self.rng = rand::rngs::StdRng::seed_from_u64(self.seed.wrapping_add(reg.agent));
    }

    /// Greedy reads the grid by hand in the `lcx` layout (row 0 ahead, a
    /// 15 m disk), whatever layout the world's learned policies use.
    fn encoder(&self, _world: EncoderLayout) -> EncoderLayout {
        EncoderLayout::Lcx
    }

    fn decide(&mut self, sensed: &Sensed<'_>, mask: ActionMask) -> Result<Action, PolicyError> {
        self.advance_wander(sensed.elapsed);
        let view = GridView::read(&sensed.obs[..]);
        let observe = mask.observe_allowed && sensed.undetected_in_sight > 0;
        let ignore_targets = self.track_chase(observe, view.target.is_some());
        let steer = match view.target.filter(|_| !ignore_targets) {
            Some(target) => Self::chase(target),
            None => self.wander(view.blocked_ahead),
        };
        let (fwd, left) = push_away(steer.fwd, steer.left, view.repel);
        let (hold, wake) = self.hold_and_wake(steer.hold, view.near_obstacle, observe);
        Ok(Action {
            forward: fwd,
            right: -left,
            rotate: steer.rotate,
            observe,
            hold,
            wake,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcx_proto::sensor::{OBS_LEN, Scan};

    fn sensed<'a>(obs: &'a [f32; OBS_LEN], scan: &'a Scan, undetected: usize) -> Sensed<'a> {
        Sensed {
            obs,
            scan,
            undetected_in_sight: undetected,
            elapsed: 1,
        }
    }

    #[test]
    fn greedy_heads_for_the_nearest_undetected_landmark() {
        let mut obs = [0.0f32; OBS_LEN];
        // far one ahead-left, near one behind-right
        obs[CH_UNDETECTED * GRID * GRID + 2 * GRID + 5] = 1.0;
        obs[CH_UNDETECTED * GRID * GRID + 20 * GRID + 20] = 1.0; // (x -5.5, y -5.5)
        let scan = Scan::default();
        let mut g = GreedyPolicy::new(1);
        let a = g
            .decide(&sensed(&obs, &scan, 1), ActionMask::default())
            .unwrap();
        assert!(a.forward < 0.0 && a.right > 0.0, "{a:?}");
        assert!(a.observe);
        let a = g
            .decide(&sensed(&obs, &scan, 0), ActionMask::default())
            .unwrap();
        assert!(!a.observe);
        let a = g
            .decide(
                &sensed(&obs, &scan, 3),
                ActionMask {
                    observe_allowed: false,
                },
            )
            .unwrap();
        assert!(!a.observe);
    }

    #[test]
    fn greedy_turns_away_from_a_wall_ahead() {
        let mut obs = [0.0f32; OBS_LEN];
        for row in 11..14 {
            for col in 10..20 {
                obs[CH_OBSTACLE * GRID * GRID + row * GRID + col] = 1.0;
            }
        }
        let scan = Scan::default();
        let a = GreedyPolicy::new(1)
            .decide(&sensed(&obs, &scan, 0), ActionMask::default())
            .unwrap();
        assert!(a.forward <= 0.0, "{a:?}");
        assert!(a.rotate.abs() > 0.5);
    }

    /// Drives a greedy policy over a fixed grid for `ticks` ticks, at every
    /// tick or following its holds; returns the per-tick commands and the
    /// number of decisions.
    fn greedy_commands(
        g: &mut GreedyPolicy,
        obs: &[f32; OBS_LEN],
        ticks: usize,
        holds: bool,
    ) -> (Vec<[f32; 3]>, usize) {
        let scan = Scan::default();
        let (mut cmds, mut decisions, mut elapsed) = (Vec::new(), 0, 0);
        while cmds.len() < ticks {
            let a = g
                .decide(
                    &Sensed {
                        obs,
                        scan: &scan,
                        undetected_in_sight: 0,
                        elapsed,
                    },
                    ActionMask::default(),
                )
                .unwrap();
            decisions += 1;
            let n = if holds { a.hold.max(1) as usize } else { 1 };
            if n > 1 {
                assert!(
                    a.wake.obstacle_within_m.is_some(),
                    "a wander hold must wake near obstacles"
                );
            }
            cmds.extend(std::iter::repeat_n(a.command(), n));
            elapsed = n as u32;
        }
        cmds.truncate(ticks);
        (cmds, decisions)
    }

    #[test]
    fn greedy_wander_holds_drive_what_deciding_every_tick_does() {
        let obs = [0.0f32; OBS_LEN];
        let (c1, d1) = greedy_commands(&mut GreedyPolicy::new(5), &obs, 20_000, false);
        let (c2, d2) = greedy_commands(&mut GreedyPolicy::new(5), &obs, 20_000, true);
        assert_eq!(c1, c2);
        assert_eq!(d1, 20_000);
        assert!(d2 < 1_000, "{d2} decisions for 20000 ticks of wander");
        // it does turn now and then (about 1% of decisions start a turn)
        let turning = c1.iter().filter(|c| c[2] != 0.0).count();
        assert!(turning > 200 && turning < 4_000, "{turning} turning ticks");
    }

    #[test]
    fn greedy_gives_up_a_chase_that_never_comes_into_sight() {
        let mut obs = [0.0f32; OBS_LEN];
        // an undetected landmark 5.5 m ahead that never comes into line of sight
        obs[CH_UNDETECTED * GRID * GRID + 9 * GRID + 14] = 1.0;
        let scan = Scan::default();
        let mut g = GreedyPolicy::new(2);
        let mut chase = 0;
        for _ in 0..GREEDY_CHASE_LIMIT {
            let a = g
                .decide(&sensed(&obs, &scan, 0), ActionMask::default())
                .unwrap();
            assert_eq!(a.hold, 1, "a chase decides every tick");
            chase += usize::from(a.rotate.abs() > 0.0 || a.right != 0.0);
        }
        assert!(chase > 0, "it turned toward the landmark");
        // given up: wander straight ahead, holding, with the landmark ignored
        let a = g
            .decide(&sensed(&obs, &scan, 0), ActionMask::default())
            .unwrap();
        assert!(a.hold > 1 && a.hold <= GREEDY_GIVE_UP_TICKS, "{a:?}");
        assert!(!a.wake.landmark_enters_range);
        assert_eq!(g.stats()["chases_given_up"], 1);
        // after the wander it chases again
        let a = g
            .decide(
                &Sensed {
                    obs: &obs,
                    scan: &scan,
                    undetected_in_sight: 0,
                    elapsed: GREEDY_GIVE_UP_TICKS,
                },
                ActionMask::default(),
            )
            .unwrap();
        assert_eq!(a.hold, 1, "{a:?}");
        // an undetected landmark in sight is observed at once
        let a = g
            .decide(&sensed(&obs, &scan, 1), ActionMask::default())
            .unwrap();
        assert!(a.observe);
    }
}
