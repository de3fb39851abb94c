//! Scenarios: arena, box obstacles, landmark placement (LPA / grid-union),
//! destruction, start poses; the map file (JSON) and its PNG rendering.
//!
//! - this file: [`ScenarioConfig`], [`MapFile`] (generate, check, load,
//!   save);
//! - `placement`: start poses, obstacles and landmarks on the arena.

use std::path::Path;

use lcx_proto::sim_api::{LandmarkInfo, Pose, Rect};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::geom::segment_hits_rect;

mod placement;
#[cfg(test)]
mod tests;

use placement::place_obstacles;
pub use placement::{place_landmarks, start_poses};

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
/// Most agents (start poses) one scenario has.
pub const MAX_AGENTS: usize = 64;
/// An occupancy target is a fraction of the arena below this.
pub const MAX_OCCUPANCY: f32 = 0.9;
/// The smallest footprint radius B, metres.
pub const MIN_FOOTPRINT: f32 = 1.0;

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
                .any(|r| !(r.is_finite() && *r >= MIN_FOOTPRINT))
        {
            return Err(SimError::Config(format!(
                "footprints must be a non-empty list of radii >= {MIN_FOOTPRINT} m"
            )));
        }
        if !(0.0..=1.0).contains(&self.destroy) {
            return Err(SimError::Config(format!(
                "destroy must be in [0, 1], got {}",
                self.destroy
            )));
        }
        if let ObstacleSpec::Occupancy(f) = self.obstacles
            && !(0.0..MAX_OCCUPANCY).contains(&f)
        {
            return Err(SimError::Config(format!(
                "occupancy must be in [0, {MAX_OCCUPANCY}), got {f}"
            )));
        }
        if self.agents == 0 || self.agents > MAX_AGENTS {
            return Err(SimError::Config(format!(
                "agents must be in 1..={MAX_AGENTS}, got {}",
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
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Read {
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
        std::fs::write(path, text).map_err(|source| SimError::Write {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Whether the segment between two points is free of obstacles.
    pub fn line_of_sight(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        !self.obstacles.iter().any(|o| segment_hits_rect(a, b, o))
    }
}
