//! What an agent's sensor returns ([`Scan`], in its body frame, as far as
//! the encoder layout reaches), and the range queries the sim server's
//! wake conditions use.

use lcx_proto::sensor::{AGENT_RADIUS, SENSOR_RANGE, Scan, ScanBox, ScanLandmark};
use lcx_proto::sim_api::{Pose, Rect};

use super::World;
use crate::geom::{point_rect_distance, segment_hits_rect};

/// The most obstacles a scan tests line of sight against one by one; past
/// that many within range, it tests every obstacle.
const NEAR_CAP: usize = 64;

/// The obstacles within the sensor range of a point: only they can block a
/// line of sight from it.
struct NearObstacles {
    idx: [usize; NEAR_CAP],
    n: usize,
    /// More than [`NEAR_CAP`] are in range.
    overflow: bool,
}

impl NearObstacles {
    fn of(me: [f32; 2], obstacles: &[Rect]) -> Self {
        let mut near = NearObstacles {
            idx: [0; NEAR_CAP],
            n: 0,
            overflow: false,
        };
        for (i, o) in obstacles.iter().enumerate() {
            if point_rect_distance(me, o) <= SENSOR_RANGE {
                if near.n == NEAR_CAP {
                    near.overflow = true;
                    break;
                }
                near.idx[near.n] = i;
                near.n += 1;
            }
        }
        near
    }

    /// Whether no obstacle crosses the segment `me` -> `q`.
    fn clear(&self, me: [f32; 2], q: [f32; 2], obstacles: &[Rect]) -> bool {
        if self.overflow {
            !obstacles.iter().any(|o| segment_hits_rect(me, q, o))
        } else {
            !self.idx[..self.n]
                .iter()
                .any(|&i| segment_hits_rect(me, q, &obstacles[i]))
        }
    }
}

/// A pose and its heading's sine and cosine: turns world offsets into the
/// body frame (x forward, y left).
#[derive(Clone, Copy)]
struct Frame {
    p: Pose,
    s: f32,
    c: f32,
}

impl Frame {
    fn of(p: Pose) -> Self {
        let (s, c) = p.theta.sin_cos();
        Frame { p, s, c }
    }
    fn me(self) -> [f32; 2] {
        [self.p.x, self.p.y]
    }
    /// The world offset (dx, dy) in the body frame.
    fn body(self, dx: f32, dy: f32) -> [f32; 2] {
        [self.c * dx + self.s * dy, -self.s * dx + self.c * dy]
    }
}

impl World {
    /// The sensor scan of `agent`, into `out` (cleared first).
    pub fn scan_into(&self, agent: usize, out: &mut Scan) {
        out.landmarks.clear();
        out.agents.clear();
        out.obstacles.clear();
        out.agent_headings.clear();
        let f = Frame::of(self.pose(agent));
        self.scan_landmarks(f, out);
        self.scan_agents(agent, f, out);
        self.scan_boxes(f, out);
    }

    /// Live landmarks within the scan range, in sight when within 15 m and
    /// no obstacle crosses the segment.
    fn scan_landmarks(&self, f: Frame, out: &mut Scan) {
        let (p, me) = (f.p, f.me());
        let range = self.scan_range;
        let (r2, sight2) = (range * range, SENSOR_RANGE * SENSOR_RANGE);
        let obstacles = &self.map.obstacles;
        let near = NearObstacles::of(me, obstacles);
        self.lm_grid.for_each_near(me, |id, q| {
            let dx = q[0] - p.x;
            let dy = q[1] - p.y;
            let d2 = dx * dx + dy * dy;
            if d2 <= r2 {
                let in_sight = d2 <= sight2 && near.clear(me, q, obstacles);
                let [x, y] = f.body(dx, dy);
                out.landmarks.push(ScanLandmark { id, x, y, in_sight });
            }
        });
    }

    /// The other agents whose disk reaches into the scan range, with their
    /// headings relative to this agent's.
    fn scan_agents(&self, agent: usize, f: Frame, out: &mut Scan) {
        let p = f.p;
        for (j, a) in self.agents.iter().enumerate() {
            if j == agent {
                continue;
            }
            let rb = &self.phys.bodies[a.body];
            let t = rb.translation();
            let dx = t.x - p.x;
            let dy = t.y - p.y;
            if (dx * dx + dy * dy).sqrt() - AGENT_RADIUS <= self.scan_range {
                out.agents.push(f.body(dx, dy));
                out.agent_headings
                    .push(wrap_angle(rb.rotation().angle() - p.theta));
            }
        }
    }

    /// Obstacle and wall boxes whose nearest point is within the scan range.
    fn scan_boxes(&self, f: Frame, out: &mut Scan) {
        let (p, me) = (f.p, f.me());
        // `boxes` is the obstacles, then the four walls
        let n_obstacles = self.map.obstacles.len();
        for (i, b) in self.boxes.iter().enumerate() {
            if point_rect_distance(me, b) <= self.scan_range {
                out.obstacles.push(
                    ScanBox::from_world_aabb(
                        [b.x_min - p.x, b.y_min - p.y],
                        [b.x_max - p.x, b.y_max - p.y],
                        f.c,
                        f.s,
                    )
                    .with_wall(i >= n_obstacles),
                );
            }
        }
    }

    /// The sensor scan of `agent`.
    pub fn scan(&self, agent: usize) -> Scan {
        let mut s = Scan::default();
        self.scan_into(agent, &mut s);
        s
    }

    /// Calls `f` with the id of every live landmark within sensor range of
    /// `agent` (line of sight not required).
    fn for_each_in_range(&self, agent: usize, mut f: impl FnMut(u32)) {
        let p = self.pose(agent);
        let r2 = SENSOR_RANGE * SENSOR_RANGE;
        self.lm_grid.for_each_near([p.x, p.y], |id, q| {
            if (q[0] - p.x).powi(2) + (q[1] - p.y).powi(2) <= r2 {
                f(id);
            }
        });
    }

    /// Adds the live landmarks within sensor range of `agent` to the bitset `bits`.
    pub fn insert_in_range(&self, agent: usize, bits: &mut Vec<u32>) {
        self.for_each_in_range(agent, |id| lcx_proto::sim_api::bitset_insert(bits, id));
    }

    /// Whether a live landmark within sensor range of `agent` is missing from the bitset `known`.
    pub fn landmark_in_range_outside(&self, agent: usize, known: &[u32]) -> bool {
        let mut found = false;
        self.for_each_in_range(agent, |id| {
            found |= !lcx_proto::sim_api::bitset_contains(known, id)
        });
        found
    }
}

/// `a` in (-pi, pi].
fn wrap_angle(a: f32) -> f32 {
    let t = std::f32::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f32::consts::PI { r - t } else { r }
}

#[cfg(test)]
mod tests {
    use lcx_proto::grid_sensor::EncoderLayout;
    use lcx_proto::sim_api::{Pose, Rect};

    use crate::world::test_maps::small_map;
    use crate::world::{World, WorldConfig};

    #[test]
    fn scan_is_body_frame_with_line_of_sight() {
        let map = small_map(
            vec![Rect {
                x_min: 4.0,
                y_min: 2.0,
                x_max: 6.0,
                y_max: 20.0,
            }],
            vec![
                [10.0, 0.0],
                [10.0, 5.0],
                [0.0, 14.0],
                [0.0, 16.0],
                [-3.0, -3.0],
            ],
            vec![
                Pose {
                    x: 0.0,
                    y: 0.0,
                    theta: std::f32::consts::FRAC_PI_2,
                },
                Pose {
                    x: 0.0,
                    y: -10.0,
                    theta: 0.0,
                },
            ],
        );
        let mut w = World::new(map, WorldConfig::bounded());
        w.add_start_agents(2);
        let s = w.scan(0);
        let ids: Vec<u32> = s.landmarks.iter().map(|l| l.id).collect();
        assert_eq!(s.landmarks.len(), 4, "{ids:?}"); // id 3 is 16 m away
        let by = |id| s.landmarks.iter().find(|l| l.id == id).unwrap();
        // facing +y: world (10, 0) is to the right: body (0, -10)
        let l0 = by(0);
        assert!(l0.x.abs() < 1e-5 && (l0.y + 10.0).abs() < 1e-5 && l0.in_sight);
        // world (10, 5) is behind the box x in [4, 6], y in [2, 20]
        assert!(!by(1).in_sight);
        let l2 = by(2);
        assert!((l2.x - 14.0).abs() < 1e-5 && l2.y.abs() < 1e-5 && l2.in_sight);
        assert_eq!(s.visible_ids().len(), 3);
        // other agent at world (0, -10): behind
        assert_eq!(s.agents.len(), 1);
        assert!((s.agents[0][0] + 10.0).abs() < 1e-5);
        // the box is within range, walls are not (arena half-size 50)
        assert_eq!(s.obstacles.len(), 1);
        assert!(!s.obstacles[0].wall);
    }

    #[test]
    fn scan_marks_the_outer_walls() {
        // 5 m above the bottom wall (arena half-size 50): that wall only
        let map = small_map(
            vec![],
            vec![],
            vec![Pose {
                x: 0.0,
                y: -45.0,
                theta: 0.0,
            }],
        );
        let mut w = World::new(map, WorldConfig::bounded());
        w.add_start_agents(1);
        let s = w.scan(0);
        assert_eq!(s.obstacles.len(), 1);
        assert!(s.obstacles[0].wall);
        assert!((s.obstacles[0].distance_to_origin() - 5.0).abs() < 1e-4);
    }

    #[test]
    fn observation_png_renders() {
        let map = small_map(
            vec![Rect {
                x_min: 4.0,
                y_min: 2.0,
                x_max: 6.0,
                y_max: 20.0,
            }],
            vec![[3.0, 0.0]],
            vec![Pose {
                x: 0.0,
                y: 0.0,
                theta: 0.0,
            }],
        );
        let mut w = World::new(map, WorldConfig::bounded());
        w.add_start_agents(1);
        let obs = lcx_proto::sensor::encode(&w.scan(0), |_| false);
        let p = std::env::temp_dir().join(format!("lcx-grid-{}.png", std::process::id()));
        crate::render::render_observation_png(&obs, EncoderLayout::Lcx, &p, 4).unwrap();
        assert_eq!(&std::fs::read(&p).unwrap()[..4], b"\x89PNG");
        std::fs::remove_file(&p).ok();
        assert!(
            crate::render::render_observation_png(&obs[..10], EncoderLayout::Lcx, &p, 4).is_err()
        );
    }
}
