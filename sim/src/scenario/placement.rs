//! Where things go on the arena: the start poses, the obstacles (rejection
//! sampling from the seed's obstacle stream) and the landmarks of both
//! placement modes.

use lcx_proto::sim_api::{Pose, Rect};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{
    LandmarkMode, MIN_LANDMARK_SPACING, OBSTACLE_LENGTH, OBSTACLE_WIDTH, ObstacleSpec,
    START_CLEARANCE, START_INSET, ScenarioConfig,
};
use crate::geom::{point_rect_distance, rects_overlap, segment_hits_rect};

/// Start poses: agent k at corner k mod 4 (counter-clockwise from the
/// bottom-left), `START_INSET` from both walls, facing the arena centre; more
/// than 4 agents are stepped 3 m further in along the diagonal.
pub fn start_poses(arena: &Rect, n: usize) -> Vec<Pose> {
    let cx = 0.5 * (arena.x_min + arena.x_max);
    let cy = 0.5 * (arena.y_min + arena.y_max);
    let corners = [
        (arena.x_min, arena.y_min, 1.0f32, 1.0f32),
        (arena.x_max, arena.y_min, -1.0, 1.0),
        (arena.x_max, arena.y_max, -1.0, -1.0),
        (arena.x_min, arena.y_max, 1.0, -1.0),
    ];
    (0..n)
        .map(|k| {
            let (x0, y0, sx, sy) = corners[k % 4];
            let ring = (k / 4) as f32 * 3.0;
            let x = x0 + sx * (START_INSET + ring);
            let y = y0 + sy * (START_INSET + ring);
            Pose {
                x,
                y,
                theta: (cy - y).atan2(cx - x),
            }
        })
        .collect()
}

pub(super) fn place_obstacles(cfg: &ScenarioConfig, starts: &[Pose]) -> Vec<Rect> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    rng.set_stream(1);
    let a = &cfg.arena;
    let mut out: Vec<Rect> = Vec::new();
    let (target_count, target_occ) = match cfg.obstacles {
        ObstacleSpec::Count(n) => (n, f32::INFINITY),
        ObstacleSpec::Occupancy(f) => (usize::MAX, f),
    };
    if target_count == 0 || target_occ <= 0.0 {
        return out;
    }
    let mut area = 0.0f32;
    let mut failures = 0usize;
    while out.len() < target_count && area / a.area() < target_occ {
        let len = rng.random_range(OBSTACLE_LENGTH.0..=OBSTACLE_LENGTH.1);
        let wid = rng.random_range(OBSTACLE_WIDTH.0..=OBSTACLE_WIDTH.1);
        if len >= a.width() || wid >= a.height() {
            break;
        }
        let x0 = rng.random_range(a.x_min..=(a.x_max - len));
        let y0 = rng.random_range(a.y_min..=(a.y_max - wid));
        let r = Rect {
            x_min: x0,
            y_min: y0,
            x_max: x0 + len,
            y_max: y0 + wid,
        };
        let clear_of_starts = starts
            .iter()
            .all(|s| point_rect_distance([s.x, s.y], &r) > START_CLEARANCE);
        let clear_of_others = out.iter().all(|o| !rects_overlap(o, &r, 0.0));
        if clear_of_starts && clear_of_others {
            let total = a.area();
            if (area + r.area()) / total > target_occ {
                // the last obstacle of an occupancy target: keep it only if it
                // brings the occupancy closer to the target
                if (area + r.area()) / total - target_occ < target_occ - area / total {
                    out.push(r);
                }
                break;
            }
            area += r.area();
            out.push(r);
            failures = 0;
        } else {
            failures += 1;
            if failures > 10_000 {
                tracing::warn!(placed = out.len(), "could not place more obstacles");
                break;
            }
        }
    }
    out
}

/// Landmark positions for the given mode (before destruction).
pub fn place_landmarks(
    arena: &Rect,
    obstacles: &[Rect],
    mode: LandmarkMode,
    footprints: &[f32],
) -> Vec<[f32; 2]> {
    let free = |p: [f32; 2]| {
        arena.contains(p[0], p[1]) && !obstacles.iter().any(|o| o.contains(p[0], p[1]))
    };
    let visible = |a: [f32; 2], b: [f32; 2]| !obstacles.iter().any(|o| segment_hits_rect(a, b, o));
    let mut pts: Vec<[f32; 2]> = Vec::new();
    let mut index = PointIndex::new(*arena, 25.0);
    // first landmark: arena centre, or the nearest free point (spiral out)
    let c = [
        0.5 * (arena.x_min + arena.x_max),
        0.5 * (arena.y_min + arena.y_max),
    ];
    let mut first = None;
    'search: for ring in 0..2000 {
        let r = ring as f32 * 0.5;
        let n = (ring * 8).max(1);
        for k in 0..n {
            let t = k as f32 / n as f32 * std::f32::consts::TAU;
            let p = [c[0] + r * t.cos(), c[1] + r * t.sin()];
            if free(p) {
                first = Some(p);
                break 'search;
            }
        }
    }
    if let Some(p) = first {
        index.insert(p, 0);
        pts.push(p);
    }
    for &r in footprints {
        let nx = (arena.width() / r).floor() as usize;
        let ny = (arena.height() / r).floor() as usize;
        for iy in 0..=ny {
            for ix in 0..=nx {
                let p = [arena.x_min + ix as f32 * r, arena.y_min + iy as f32 * r];
                if !free(p) {
                    continue;
                }
                if index.any_within(p, MIN_LANDMARK_SPACING, &pts, |_| true) {
                    continue;
                }
                if mode == LandmarkMode::Lpa && index.any_within(p, r, &pts, |q| visible(p, q)) {
                    continue;
                }
                index.insert(p, pts.len());
                pts.push(p);
            }
        }
    }
    pts
}

/// A uniform bucket grid over points.
struct PointIndex {
    arena: Rect,
    cell: f32,
    nx: usize,
    ny: usize,
    buckets: Vec<Vec<usize>>,
}

impl PointIndex {
    fn new(arena: Rect, cell: f32) -> Self {
        let nx = (arena.width() / cell).ceil() as usize + 1;
        let ny = (arena.height() / cell).ceil() as usize + 1;
        PointIndex {
            arena,
            cell,
            nx,
            ny,
            buckets: vec![Vec::new(); nx * ny],
        }
    }
    fn key(&self, p: [f32; 2]) -> (usize, usize) {
        let ix =
            (((p[0] - self.arena.x_min) / self.cell).floor().max(0.0) as usize).min(self.nx - 1);
        let iy =
            (((p[1] - self.arena.y_min) / self.cell).floor().max(0.0) as usize).min(self.ny - 1);
        (ix, iy)
    }
    fn insert(&mut self, p: [f32; 2], i: usize) {
        let (ix, iy) = self.key(p);
        self.buckets[iy * self.nx + ix].push(i);
    }
    fn any_within(
        &self,
        p: [f32; 2],
        r: f32,
        pts: &[[f32; 2]],
        mut pred: impl FnMut([f32; 2]) -> bool,
    ) -> bool {
        let (lx, ly) = self.key([p[0] - r, p[1] - r]);
        let (hx, hy) = self.key([p[0] + r, p[1] + r]);
        for iy in ly..=hy {
            for ix in lx..=hx {
                for &i in &self.buckets[iy * self.nx + ix] {
                    let q = pts[i];
                    let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                    if d2 <= r * r && pred(q) {
                        return true;
                    }
                }
            }
        }
        false
    }
}
