//! One physical world: rapier2d bodies for agents, walls and obstacles;
//! the drive (a bounded-force velocity command, or the authors' Unity law);
//! contact events; the sensor scan, as far as the encoder layout needs.
//!
//! - this file: [`WorldConfig`], [`World`], building it, agents and their
//!   commands, one decision;
//! - `physics`: one rapier step with the drive, and the contacts it starts;
//! - `free_space`: the closed-form decision taken when nothing can touch;
//! - `scan`: what an agent's sensor returns, and range queries;
//! - `landmark_grid`: live landmarks bucketed for those queries.

use lcx_proto::drive::Drive;
use lcx_proto::grid_sensor::EncoderLayout;
use lcx_proto::preset::WorldPreset;
use lcx_proto::sensor::{AGENT_RADIUS, SENSOR_RANGE};
use lcx_proto::sim_api::{CollisionEvent, Pose, Rect};
use rapier2d::prelude::*;

use crate::geom::{point_rect_distance, segment_hits_rect};
use crate::scenario::MapFile;

mod free_space;
mod landmark_grid;
mod physics;
mod scan;
#[cfg(test)]
mod test_maps;

use landmark_grid::LandmarkGrid;
use physics::{Collector, TAG_AGENT, TAG_OBSTACLE, TAG_WALL};

/// The drive's limits, shared with the agent and the training bindings.
pub use lcx_proto::drive::{MAX_SPEED, MAX_YAW_RATE};
/// Wall thickness, metres (walls are boxes just outside the arena).
pub const WALL_THICKNESS: f32 = 10.0;

/// Physics and control parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldConfig {
    /// Physics step, seconds.
    pub dt: f32,
    /// Physics steps per decision.
    pub decision_steps: u32,
    /// Largest linear acceleration the drive can produce, m/s^2 (force bound / mass).
    pub max_accel: f32,
    /// Largest angular acceleration, rad/s^2 (torque bound / inertia).
    pub max_ang_accel: f32,
    /// Rapier solver iterations (default 4; fewer is faster and still fine
    /// for disks against boxes).
    pub solver_iterations: usize,
    /// When, at the start of a decision, no agent can reach any box or other
    /// agent within the decision (distance > reach + 0.25 m), integrate the
    /// same drive law in closed form instead of calling rapier, and write the
    /// bodies back. Contacts cannot start in such a decision, so events are
    /// unchanged; trajectories agree with rapier's to float rounding.
    pub free_space_shortcut: bool,
    /// How actions move the agents.
    pub drive: Drive,
    /// The grid layout the agents' observations use; it sets how far a scan
    /// reaches ([`EncoderLayout::scan_range`]).
    pub encoder: EncoderLayout,
}

impl WorldConfig {
    /// The physics defaults with `preset`'s drive and encoder layout.
    pub fn with_preset(preset: WorldPreset) -> Self {
        WorldConfig {
            dt: lcx_proto::drive::PHYSICS_DT_S,
            decision_steps: lcx_proto::drive::DECISION_STEPS,
            max_accel: 20.0,
            max_ang_accel: 100.0,
            solver_iterations: 4,
            free_space_shortcut: true,
            drive: preset.drive,
            encoder: preset.encoder,
        }
    }

    /// The paper's world ([`WorldPreset::PAPER`]), which is the default.
    pub fn paper() -> Self {
        Self::with_preset(WorldPreset::PAPER)
    }

    /// The bounded world ([`WorldPreset::BOUNDED`]): the bounded drive and
    /// the `lcx` layout.
    pub fn bounded() -> Self {
        Self::with_preset(WorldPreset::BOUNDED)
    }

    /// This world's drive and encoder layout.
    pub fn preset(&self) -> WorldPreset {
        WorldPreset {
            drive: self.drive,
            encoder: self.encoder,
        }
    }
}

impl Default for WorldConfig {
    /// [`WorldPreset::default`] with the physics defaults.
    fn default() -> Self {
        Self::with_preset(WorldPreset::default())
    }
}

struct AgentBody {
    body: RigidBodyHandle,
    action: [f32; 3],
    /// Contacts started since the buffer was last drained.
    events: Vec<CollisionEvent>,
    collisions: u64,
}

/// A world: map ground truth plus rapier state.
pub struct World {
    cfg: WorldConfig,
    map: MapFile,
    /// How far a scan reaches: the encoder layout's range (at least the
    /// 15 m observation range).
    scan_range: f32,
    /// Live landmarks bucketed by a grid of scan-range cells.
    lm_grid: LandmarkGrid,
    /// Obstacles then the four walls, for scans.
    boxes: Vec<Rect>,
    phys: PhysicsWorld,
    collector: Collector,
    agents: Vec<AgentBody>,
    step: u64,
    /// Decisions taken, and how many of them took the free-space shortcut.
    decisions: u64,
    free_decisions: u64,
    mass: f32,
    inertia: f32,
}

/// The four wall boxes just outside `a`: left, right, bottom, top.
fn walls(a: &Rect) -> [Rect; 4] {
    let t = WALL_THICKNESS;
    [
        Rect {
            x_min: a.x_min - t,
            y_min: a.y_min - t,
            x_max: a.x_min,
            y_max: a.y_max + t,
        },
        Rect {
            x_min: a.x_max,
            y_min: a.y_min - t,
            x_max: a.x_max + t,
            y_max: a.y_max + t,
        },
        Rect {
            x_min: a.x_min,
            y_min: a.y_min - t,
            x_max: a.x_max,
            y_max: a.y_min,
        },
        Rect {
            x_min: a.x_min,
            y_min: a.y_max,
            x_max: a.x_max,
            y_max: a.y_max + t,
        },
    ]
}

impl World {
    /// Build the world with no agents.
    pub fn new(map: MapFile, cfg: WorldConfig) -> World {
        let mut phys = PhysicsWorld::new();
        phys.gravity = Vector::ZERO;
        phys.integration_parameters.dt = cfg.dt;
        phys.integration_parameters.num_solver_iterations = cfg.solver_iterations.max(1);
        let walls = walls(&map.arena);
        for (tag, r) in map
            .obstacles
            .iter()
            .map(|r| (TAG_OBSTACLE, r))
            .chain(walls.iter().map(|r| (TAG_WALL, r)))
        {
            let c = ColliderBuilder::cuboid(0.5 * r.width(), 0.5 * r.height())
                .translation(Vector::new(
                    0.5 * (r.x_min + r.x_max),
                    0.5 * (r.y_min + r.y_max),
                ))
                .friction(0.0)
                .restitution(0.0)
                .user_data(tag);
            phys.insert_collider(c, None);
        }
        let mut boxes = map.obstacles.clone();
        boxes.extend_from_slice(&walls);
        let scan_range = cfg.encoder.scan_range().max(SENSOR_RANGE);
        let lm_grid = LandmarkGrid::new(&map, scan_range);
        let density = 1.0;
        let mass = density * std::f32::consts::PI * AGENT_RADIUS * AGENT_RADIUS;
        let inertia = 0.5 * mass * AGENT_RADIUS * AGENT_RADIUS;
        World {
            cfg,
            map,
            scan_range,
            lm_grid,
            boxes,
            phys,
            collector: Collector::default(),
            agents: Vec::new(),
            step: 0,
            decisions: 0,
            free_decisions: 0,
            mass,
            inertia,
        }
    }

    /// Add an agent at `pose`; returns its index.
    pub fn add_agent(&mut self, pose: Pose) -> usize {
        let idx = self.agents.len();
        let rb = RigidBodyBuilder::dynamic()
            .translation(Vector::new(pose.x, pose.y))
            .rotation(pose.theta)
            .can_sleep(false)
            .user_data(idx as u128)
            .build();
        let body = self.phys.insert_body(rb);
        let col = ColliderBuilder::ball(AGENT_RADIUS)
            .density(1.0)
            .friction(0.0)
            .restitution(0.0)
            .active_events(ActiveEvents::COLLISION_EVENTS)
            .user_data(TAG_AGENT | idx as u128);
        self.phys.insert_collider(col, Some(body));
        self.agents.push(AgentBody {
            body,
            action: [0.0; 3],
            events: Vec::new(),
            collisions: 0,
        });
        idx
    }

    /// Start pose of agent slot `k`: the map's, or, past the map's list,
    /// the default corner pattern (`scenario::start_poses`).
    pub fn start_pose(&self, k: usize) -> Pose {
        match self.map.starts.get(k) {
            Some(p) => *p,
            None => crate::scenario::start_poses(&self.map.arena, k + 1)[k],
        }
    }

    /// Add agents 0..n at their start poses.
    pub fn add_start_agents(&mut self, n: usize) {
        for k in 0..n {
            let p = self.start_pose(k);
            self.add_agent(p);
        }
    }

    pub fn map(&self) -> &MapFile {
        &self.map
    }
    pub fn config(&self) -> &WorldConfig {
        &self.cfg
    }
    pub fn num_agents(&self) -> usize {
        self.agents.len()
    }
    /// Physics steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }
    /// Decisions taken and, of those, decisions that took the free-space shortcut.
    pub fn decision_counts(&self) -> (u64, u64) {
        (self.decisions, self.free_decisions)
    }

    /// Set the body-frame command `[forward, right, rotate]` (clamped to
    /// [-1, 1]; NaN counts as 0) held until changed.
    pub fn set_action(&mut self, agent: usize, action: [f32; 3]) {
        let a = &mut self.agents[agent];
        for (dst, v) in a.action.iter_mut().zip(action) {
            *dst = if v.is_nan() { 0.0 } else { v.clamp(-1.0, 1.0) };
        }
    }

    pub fn action(&self, agent: usize) -> [f32; 3] {
        self.agents[agent].action
    }

    pub fn pose(&self, agent: usize) -> Pose {
        let rb = &self.phys.bodies[self.agents[agent].body];
        let t = rb.translation();
        Pose {
            x: t.x,
            y: t.y,
            theta: rb.rotation().angle(),
        }
    }

    /// Contacts started so far by `agent`.
    pub fn collision_count(&self, agent: usize) -> u64 {
        self.agents[agent].collisions
    }

    /// Take the contact events of `agent` since the last call.
    pub fn drain_events(&mut self, agent: usize) -> Vec<CollisionEvent> {
        std::mem::take(&mut self.agents[agent].events)
    }

    /// Number of contact events pending for `agent`, then clear them.
    pub fn clear_events(&mut self, agent: usize) -> usize {
        let a = &mut self.agents[agent];
        let n = a.events.len();
        a.events.clear();
        n
    }

    /// One decision: `decision_steps` physics steps with the held actions.
    pub fn decision_step(&mut self) {
        self.decisions += 1;
        if self.cfg.free_space_shortcut && self.all_clear() {
            self.free_decisions += 1;
            self.free_steps(self.cfg.decision_steps);
            return;
        }
        for _ in 0..self.cfg.decision_steps {
            self.physics_step();
        }
    }

    /// Whether `b` is visible from `a` (no obstacle crosses the segment).
    pub fn line_of_sight(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        !self
            .map
            .obstacles
            .iter()
            .any(|o| segment_hits_rect(a, b, o))
    }

    /// Distance from `agent`'s centre to the nearest obstacle or wall, metres.
    pub fn obstacle_distance(&self, agent: usize) -> f32 {
        let p = self.pose(agent);
        self.boxes
            .iter()
            .map(|b| point_rect_distance([p.x, p.y], b))
            .fold(f32::INFINITY, f32::min)
    }
}
