//! Scenarios: arena, box obstacles, landmark placement (LPA / grid-union),
//! destruction, start poses; the map file (JSON) and its PNG rendering.

use std::path::Path;

use lcx_proto::sim_api::{LandmarkInfo, Pose, Rect};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::geom::{point_rect_distance, rects_overlap, segment_hits_rect};

/// The default arena: x in [-239, 239] m, y in [-140.5, 140.5] m.
pub const DEFAULT_ARENA: Rect = Rect {
    x_min: -239.0,
    y_min: -140.5,
    x_max: 239.0,
    y_max: 140.5,
};
/// Obstacle length along x, metres.
pub const OBSTACLE_LENGTH: (f32, f32) = (50.0, 100.0);
/// Obstacle width along y, metres.
pub const OBSTACLE_WIDTH: (f32, f32) = (20.0, 50.0);
/// Start poses sit this far from both walls of their corner.
pub const START_INSET: f32 = 5.0;
/// No obstacle comes within this distance of a start position.
pub const START_CLEARANCE: f32 = 15.0;
/// Landmarks are never closer than this to each other.
pub const MIN_LANDMARK_SPACING: f32 = 0.5;

/// How landmarks are placed (docs/design.md#4-landmark-placement).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LandmarkMode {
    /// The papers' LPA: a grid point gets a landmark only when no landmark
    /// within the footprint radius is visible from it.
    Lpa,
    /// What the authors' Unity code produces: a landmark on every free grid
    /// point of every footprint.
    #[default]
    GridUnion,
}

impl std::str::FromStr for LandmarkMode {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        match s {
            "lpa" => Ok(LandmarkMode::Lpa),
            "grid-union" => Ok(LandmarkMode::GridUnion),
            other => Err(SimError::Config(format!(
                "unknown landmark mode {other:?} (lpa | grid-union)"
            ))),
        }
    }
}

/// How many obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleSpec {
    /// Exactly this many (fewer if they cannot be placed; a warning is logged).
    Count(usize),
    /// Add obstacles until this fraction of the arena area is covered (the
    /// last one is kept only if it brings the occupancy closer to the target).
    Occupancy(f32),
}

/// Everything a map is generated from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioConfig {
    pub seed: u64,
    pub arena: Rect,
    pub obstacles: ObstacleSpec,
    pub landmark_mode: LandmarkMode,
    /// Footprint radii B, in order.
    pub footprints: Vec<f32>,
    /// Destruction probability p_l.
    pub destroy: f32,
    /// Number of start poses (agents).
    pub agents: usize,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        ScenarioConfig {
            seed: 0,
            arena: DEFAULT_ARENA,
            obstacles: ObstacleSpec::Count(0),
            landmark_mode: LandmarkMode::GridUnion,
            footprints: vec![20.0, 23.0, 15.0],
            destroy: 0.0,
            agents: 4,
        }
    }
}

impl ScenarioConfig {
    pub fn validate(&self) -> Result<(), SimError> {
        let a = &self.arena;
        if !(a.x_max > a.x_min && a.y_max > a.y_min && a.area().is_finite()) {
            return Err(SimError::Config(
                "arena must have x_max > x_min and y_max > y_min".into(),
            ));
        }
        if self.footprints.is_empty()
            || self
                .footprints
                .iter()
                .any(|r| !(r.is_finite() && *r >= 1.0))
        {
            return Err(SimError::Config(
                "footprints must be a non-empty list of radii >= 1 m".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.destroy) {
            return Err(SimError::Config(format!(
                "destroy must be in [0, 1], got {}",
                self.destroy
            )));
        }
        if let ObstacleSpec::Occupancy(f) = self.obstacles
            && !(0.0..0.9).contains(&f)
        {
            return Err(SimError::Config(format!(
                "occupancy must be in [0, 0.9), got {f}"
            )));
        }
        if self.agents == 0 || self.agents > 64 {
            return Err(SimError::Config(format!(
                "agents must be in 1..=64, got {}",
                self.agents
            )));
        }
        Ok(())
    }
}

/// A map file: the whole ground truth of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapFile {
    pub seed: u64,
    pub arena: Rect,
    pub landmark_mode: LandmarkMode,
    pub footprints: Vec<f32>,
    pub destroy: f32,
    /// Start poses, one per agent slot.
    pub starts: Vec<Pose>,
    pub landmarks: Vec<LandmarkInfo>,
    pub obstacles: Vec<Rect>,
}

impl MapFile {
    /// Generate from a scenario config. Deterministic in the config.
    pub fn generate(cfg: &ScenarioConfig) -> Result<MapFile, SimError> {
        cfg.validate()?;
        let starts = start_poses(&cfg.arena, cfg.agents);
        let obstacles = place_obstacles(cfg, &starts);
        let placed = place_landmarks(&cfg.arena, &obstacles, cfg.landmark_mode, &cfg.footprints);
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        rng.set_stream(2);
        let landmarks = placed
            .into_iter()
            .enumerate()
            .map(|(i, p)| LandmarkInfo {
                id: i as u32,
                x: p[0],
                y: p[1],
                destroyed: rng.random::<f32>() < cfg.destroy,
            })
            .collect();
        let map = MapFile {
            seed: cfg.seed,
            arena: cfg.arena,
            landmark_mode: cfg.landmark_mode,
            footprints: cfg.footprints.clone(),
            destroy: cfg.destroy,
            starts,
            landmarks,
            obstacles,
        };
        tracing::debug!(
            seed = map.seed,
            mode = ?map.landmark_mode,
            landmarks = map.landmarks.len(),
            alive = map.alive_landmarks(),
            obstacles = map.obstacles.len(),
            occupancy = map.occupancy(),
            "generated map"
        );
        Ok(map)
    }

    pub fn alive_landmarks(&self) -> usize {
        self.landmarks.iter().filter(|l| !l.destroyed).count()
    }

    /// Fraction of the arena covered by obstacles.
    pub fn occupancy(&self) -> f32 {
        (self.obstacles.iter().map(|o| o.area()).sum::<f32>() + 0.0) / self.arena.area()
    }

    /// One line for logs and the CLI.
    pub fn summary(&self) -> String {
        format!(
            "seed {} mode {} B {:?}: {} landmarks ({} alive, {} destroyed, p_l {}), {} obstacles ({:.1}% occupancy), {} start poses",
            self.seed,
            match self.landmark_mode {
                LandmarkMode::Lpa => "lpa",
                LandmarkMode::GridUnion => "grid-union",
            },
            self.footprints,
            self.landmarks.len(),
            self.alive_landmarks(),
            self.landmarks.len() - self.alive_landmarks(),
            self.destroy,
            self.obstacles.len(),
            100.0 * self.occupancy(),
            self.starts.len()
        )
    }

    /// Checks a loaded map for consistency.
    pub fn validate(&self) -> Result<(), SimError> {
        let a = &self.arena;
        if !(a.x_max > a.x_min && a.y_max > a.y_min) {
            return Err(SimError::Map(
                "arena must have x_max > x_min and y_max > y_min".into(),
            ));
        }
        for (i, l) in self.landmarks.iter().enumerate() {
            if l.id as usize != i {
                return Err(SimError::Map(format!(
                    "landmark {i} has id {}; ids must be 0..n in order",
                    l.id
                )));
            }
            if !(l.x.is_finite() && l.y.is_finite()) {
                return Err(SimError::Map(format!(
                    "landmark {i} has a non-finite position"
                )));
            }
        }
        for o in &self.obstacles {
            if !(o.x_max > o.x_min && o.y_max > o.y_min) {
                return Err(SimError::Map(format!("obstacle {o:?} is empty")));
            }
        }
        if self.starts.is_empty() {
            return Err(SimError::Map("a map needs at least one start pose".into()));
        }
        Ok(())
    }

    pub fn load(path: &Path) -> Result<MapFile, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let map: MapFile = serde_json::from_str(&text).map_err(|source| SimError::MapParse {
            path: path.to_path_buf(),
            source,
        })?;
        map.validate()?;
        Ok(map)
    }

    pub fn save(&self, path: &Path) -> Result<(), SimError> {
        let text = serde_json::to_string_pretty(self).map_err(SimError::MapEncode)?;
        std::fs::write(path, text).map_err(|source| SimError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Whether the segment between two points is free of obstacles.
    pub fn line_of_sight(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        !self.obstacles.iter().any(|o| segment_hits_rect(a, b, o))
    }
}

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

fn place_obstacles(cfg: &ScenarioConfig, starts: &[Pose]) -> Vec<Rect> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_arena_counts() {
        let a = DEFAULT_ARENA;
        let gu = place_landmarks(&a, &[], LandmarkMode::GridUnion, &[20.0, 23.0, 15.0]);
        assert_eq!(gu.len(), 1199);
        let lpa = place_landmarks(&a, &[], LandmarkMode::Lpa, &[50.0, 23.0, 15.0]);
        assert!((200..400).contains(&lpa.len()), "{}", lpa.len());
    }

    #[test]
    fn generation_is_deterministic_and_valid() {
        let cfg = ScenarioConfig {
            seed: 7,
            obstacles: ObstacleSpec::Count(10),
            destroy: 0.2,
            ..Default::default()
        };
        let m1 = MapFile::generate(&cfg).unwrap();
        let m2 = MapFile::generate(&cfg).unwrap();
        assert_eq!(m1, m2);
        assert_eq!(m1.obstacles.len(), 10);
        m1.validate().unwrap();
        for (i, o) in m1.obstacles.iter().enumerate() {
            assert!(
                o.width() >= 50.0 && o.width() <= 100.0 && o.height() >= 20.0 && o.height() <= 50.0
            );
            assert!(
                o.x_min >= m1.arena.x_min
                    && o.x_max <= m1.arena.x_max
                    && o.y_min >= m1.arena.y_min
                    && o.y_max <= m1.arena.y_max
            );
            for p in &m1.obstacles[i + 1..] {
                assert!(!rects_overlap(o, p, 0.0));
            }
            for s in &m1.starts {
                assert!(point_rect_distance([s.x, s.y], o) > START_CLEARANCE);
            }
        }
        for l in &m1.landmarks {
            assert!(!m1.obstacles.iter().any(|o| o.contains(l.x, l.y)));
        }
        let destroyed = m1.landmarks.len() - m1.alive_landmarks();
        let frac = destroyed as f32 / m1.landmarks.len() as f32;
        assert!((0.15..0.25).contains(&frac), "{frac}");
        let other = MapFile::generate(&ScenarioConfig {
            seed: 8,
            ..cfg.clone()
        })
        .unwrap();
        assert_ne!(other.obstacles, m1.obstacles);
    }

    #[test]
    fn occupancy_target() {
        let cfg = ScenarioConfig {
            seed: 3,
            obstacles: ObstacleSpec::Occupancy(0.227),
            ..Default::default()
        };
        let m = MapFile::generate(&cfg).unwrap();
        assert!((m.occupancy() - 0.227).abs() < 0.015, "{}", m.occupancy());
    }

    #[test]
    fn lpa_respects_visibility() {
        // A wall across a strip-shaped arena: LPA places landmarks that are
        // closer than r to an earlier one when the wall hides it.
        let a = Rect {
            x_min: 0.0,
            y_min: -10.0,
            x_max: 100.0,
            y_max: 10.0,
        };
        let o = [Rect {
            x_min: 49.0,
            y_min: -20.0,
            x_max: 51.0,
            y_max: 20.0,
        }];
        let with = place_landmarks(&a, &o, LandmarkMode::Lpa, &[20.0]);
        let without = place_landmarks(&a, &[], LandmarkMode::Lpa, &[20.0]);
        assert!(
            with.len() > without.len(),
            "{} vs {}",
            with.len(),
            without.len()
        );
        // LPA invariant: no two landmarks within r see each other
        for (i, p) in with.iter().enumerate() {
            for q in &with[i + 1..] {
                let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
                if d <= 20.0 {
                    assert!(
                        o.iter().any(|r| segment_hits_rect(*p, *q, r)),
                        "{p:?} {q:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn map_file_roundtrip() {
        let cfg = ScenarioConfig {
            seed: 1,
            obstacles: ObstacleSpec::Count(3),
            destroy: 0.1,
            ..Default::default()
        };
        let m = MapFile::generate(&cfg).unwrap();
        let dir = std::env::temp_dir().join(format!("lcx-sim-map-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("m.json");
        m.save(&p).unwrap();
        assert_eq!(MapFile::load(&p).unwrap(), m);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        assert!(
            v["landmarks"].is_array()
                && v["obstacles"].is_array()
                && v["arena"].is_object()
                && v["seed"].is_u64()
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
