//! One physical world: rapier2d bodies for agents, walls and obstacles;
//! the drive (a bounded-force velocity command, or the authors' Unity law);
//! contact events; the sensor scan, as far as the encoder layout needs.

use std::sync::Mutex;

use lcx_proto::drive::{Drive, unity_velocity_step};
use lcx_proto::grid_sensor::EncoderLayout;
use lcx_proto::sensor::{AGENT_RADIUS, SENSOR_RANGE, Scan, ScanBox, ScanLandmark};
use lcx_proto::sim_api::{CollisionEvent, ContactWith, Pose, Rect};
use rapier2d::prelude::*;

use crate::geom::{point_rect_distance, segment_hits_rect};
use crate::scenario::MapFile;

/// The drive's limits, shared with the agent and the training bindings.
pub use lcx_proto::drive::{MAX_SPEED, MAX_YAW_RATE};
/// Wall thickness, metres (walls are boxes just outside the arena).
pub const WALL_THICKNESS: f32 = 10.0;

const TAG_WALL: u128 = 1 << 64;
const TAG_OBSTACLE: u128 = 2 << 64;
const TAG_AGENT: u128 = 3 << 64;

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

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            dt: lcx_proto::drive::PHYSICS_DT_S,
            decision_steps: lcx_proto::drive::DECISION_STEPS,
            max_accel: 20.0,
            max_ang_accel: 100.0,
            solver_iterations: 4,
            free_space_shortcut: true,
            drive: Drive::default(),
            encoder: EncoderLayout::default(),
        }
    }
}

/// Collects contact starts during a physics step.
#[derive(Default)]
struct Collector {
    started: Mutex<Vec<(ColliderHandle, ColliderHandle)>>,
}

impl EventHandler for Collector {
    fn handle_collision_event(
        &self,
        _b: &RigidBodySet,
        _c: &ColliderSet,
        event: rapier2d::geometry::CollisionEvent,
        _p: Option<&ContactPair>,
    ) {
        if let rapier2d::geometry::CollisionEvent::Started(a, b, _) = event {
            self.started
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push((a, b));
        }
    }
    fn handle_contact_force_event(
        &self,
        _dt: Real,
        _b: &RigidBodySet,
        _c: &ColliderSet,
        _p: &ContactPair,
        _m: Real,
    ) {
    }
    fn handle_soft_body_tear_event(&self, _s: &SoftBodySet, _e: &SoftBodyTearEvent) {}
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

impl World {
    /// Build the world with no agents.
    pub fn new(map: MapFile, cfg: WorldConfig) -> World {
        let mut phys = PhysicsWorld::new();
        phys.gravity = Vector::ZERO;
        phys.integration_parameters.dt = cfg.dt;
        phys.integration_parameters.num_solver_iterations = cfg.solver_iterations.max(1);
        let a = map.arena;
        let t = WALL_THICKNESS;
        let walls = [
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
        ];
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

    /// One physics step: the drive, then rapier.
    pub fn physics_step(&mut self) {
        let dt = self.cfg.dt;
        let max_dv = self.cfg.max_accel * dt;
        let max_dw = self.cfg.max_ang_accel * dt;
        for a in &self.agents {
            let rb = &mut self.phys.bodies[a.body];
            if self.cfg.drive == Drive::Unity {
                // the velocity law written into the body, rotation kinematic
                let v =
                    unity_velocity_step(rb.linvel().into(), unity_dv(*rb.rotation(), a.action), dt);
                rb.set_linvel(Vector::new(v[0], v[1]), false);
                rb.set_angvel(a.action[2] * MAX_YAW_RATE, false);
                continue;
            }
            let rot = *rb.rotation();
            let (s, c) = (rot.sin(), rot.cos());
            // body command: forward along heading, right = -left
            let vf = a.action[0] * MAX_SPEED;
            let vl = -a.action[1] * MAX_SPEED;
            let want = Vector::new(c * vf - s * vl, s * vf + c * vl);
            let mut dv = want - rb.linvel();
            let n = dv.length();
            if n > max_dv {
                dv *= max_dv / n;
            }
            // bounded force F = m dv / dt, applied over this step as an impulse
            rb.apply_impulse(dv * self.mass, false);
            let dw = (a.action[2] * MAX_YAW_RATE - rb.angvel()).clamp(-max_dw, max_dw);
            rb.apply_torque_impulse(dw * self.inertia, false);
        }
        self.phys.step_with_events(&(), &self.collector);
        self.step += 1;
        let started = std::mem::take(
            &mut *self
                .collector
                .started
                .lock()
                .unwrap_or_else(|e| e.into_inner()),
        );
        for (h1, h2) in started {
            let t1 = self
                .phys
                .colliders
                .get(h1)
                .map(|c| c.user_data)
                .unwrap_or(0);
            let t2 = self
                .phys
                .colliders
                .get(h2)
                .map(|c| c.user_data)
                .unwrap_or(0);
            self.record_contact(t1, t2);
            self.record_contact(t2, t1);
        }
    }

    fn record_contact(&mut self, me: u128, other: u128) {
        if me & (3 << 64) != TAG_AGENT {
            return;
        }
        let idx = (me & 0xffff_ffff) as usize;
        let with = match other & (3 << 64) {
            TAG_WALL => ContactWith::Wall,
            TAG_OBSTACLE => ContactWith::Obstacle,
            TAG_AGENT => ContactWith::Agent((other & 0xffff_ffff) as u32),
            _ => return,
        };
        if let Some(a) = self.agents.get_mut(idx) {
            a.events.push(CollisionEvent {
                step: self.step,
                with,
            });
            a.collisions += 1;
        }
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

    /// Whether no agent can touch anything during the next decision.
    fn all_clear(&self) -> bool {
        let horizon = self.cfg.dt * self.cfg.decision_steps as f32;
        let gain = self
            .cfg
            .drive
            .max_speed_gain_per_step(self.cfg.max_accel, self.cfg.dt)
            * self.cfg.decision_steps as f32;
        let top = MAX_SPEED * std::f32::consts::SQRT_2;
        let mut reach = [0.0f32; 64];
        let mut pos = [[0.0f32; 2]; 64];
        if self.agents.len() > 64 {
            return false;
        }
        for (i, a) in self.agents.iter().enumerate() {
            let rb = &self.phys.bodies[a.body];
            let v = match self.cfg.drive {
                Drive::Bounded => rb.linvel().length().max(top),
                Drive::Unity => rb.linvel().length() + gain,
            };
            reach[i] = v * horizon + 0.25;
            let t = rb.translation();
            pos[i] = [t.x, t.y];
            for b in &self.boxes {
                if point_rect_distance(pos[i], b) <= AGENT_RADIUS + reach[i] {
                    return false;
                }
            }
            for j in 0..i {
                let d = ((pos[i][0] - pos[j][0]).powi(2) + (pos[i][1] - pos[j][1]).powi(2)).sqrt();
                if d <= 2.0 * AGENT_RADIUS + reach[i] + reach[j] {
                    return false;
                }
            }
        }
        true
    }

    /// `n` steps of the drive law and free motion (symplectic Euler, as
    /// rapier integrates a body without contacts), then write the bodies back.
    fn free_steps(&mut self, n: u32) {
        let dt = self.cfg.dt;
        let max_dv = self.cfg.max_accel * dt;
        let max_dw = self.cfg.max_ang_accel * dt;
        for a in &self.agents {
            let rb = &mut self.phys.bodies[a.body];
            let mut p = rb.translation();
            let mut rot = *rb.rotation();
            let mut v = rb.linvel();
            let mut w = rb.angvel();
            for _ in 0..n {
                if self.cfg.drive == Drive::Unity {
                    let nv = unity_velocity_step(v.into(), unity_dv(rot, a.action), dt);
                    v = Vector::new(nv[0], nv[1]);
                    w = a.action[2] * MAX_YAW_RATE;
                    p += v * dt;
                    rot = Rotation::new(w * dt) * rot;
                    continue;
                }
                let (s, c) = (rot.sin(), rot.cos());
                let vf = a.action[0] * MAX_SPEED;
                let vl = -a.action[1] * MAX_SPEED;
                let want = Vector::new(c * vf - s * vl, s * vf + c * vl);
                let mut dv = want - v;
                let len = dv.length();
                if len > max_dv {
                    dv *= max_dv / len;
                }
                v += dv;
                w += (a.action[2] * MAX_YAW_RATE - w).clamp(-max_dw, max_dw);
                p += v * dt;
                rot = Rotation::new(w * dt) * rot;
            }
            rb.set_position(rapier2d::math::Pose::from_parts(p, rot), false);
            rb.set_linvel(v, false);
            rb.set_angvel(w, false);
        }
        self.step += n as u64;
    }

    /// Whether `b` is visible from `a` (no obstacle crosses the segment).
    pub fn line_of_sight(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        !self
            .map
            .obstacles
            .iter()
            .any(|o| segment_hits_rect(a, b, o))
    }

    /// The sensor scan of `agent`, into `out` (cleared first).
    pub fn scan_into(&self, agent: usize, out: &mut Scan) {
        out.landmarks.clear();
        out.agents.clear();
        out.obstacles.clear();
        out.agent_headings.clear();
        let p = self.pose(agent);
        let (s, c) = p.theta.sin_cos();
        let me = [p.x, p.y];
        let range = self.scan_range;
        let (r2, sight2) = (range * range, SENSOR_RANGE * SENSOR_RANGE);
        // obstacles near the segment tests: only boxes within range can block
        let obstacles = &self.map.obstacles;
        let mut near = [0usize; 64];
        let mut nn = 0;
        let mut overflow = false;
        for (i, o) in obstacles.iter().enumerate() {
            if point_rect_distance(me, o) <= SENSOR_RANGE {
                if nn == near.len() {
                    overflow = true;
                    break;
                }
                near[nn] = i;
                nn += 1;
            }
        }
        self.lm_grid.for_each_near(me, |id, q| {
            let dx = q[0] - p.x;
            let dy = q[1] - p.y;
            let d2 = dx * dx + dy * dy;
            if d2 <= r2 {
                let in_sight = if d2 > sight2 {
                    false
                } else if overflow {
                    !obstacles.iter().any(|o| segment_hits_rect(me, q, o))
                } else {
                    !near[..nn]
                        .iter()
                        .any(|&i| segment_hits_rect(me, q, &obstacles[i]))
                };
                out.landmarks.push(ScanLandmark {
                    id,
                    x: c * dx + s * dy,
                    y: -s * dx + c * dy,
                    in_sight,
                });
            }
        });
        for (j, a) in self.agents.iter().enumerate() {
            if j == agent {
                continue;
            }
            let rb = &self.phys.bodies[a.body];
            let t = rb.translation();
            let dx = t.x - p.x;
            let dy = t.y - p.y;
            if (dx * dx + dy * dy).sqrt() - AGENT_RADIUS <= range {
                out.agents.push([c * dx + s * dy, -s * dx + c * dy]);
                out.agent_headings
                    .push(wrap_angle(rb.rotation().angle() - p.theta));
            }
        }
        // `boxes` is the obstacles, then the four walls
        let n_obstacles = obstacles.len();
        for (i, b) in self.boxes.iter().enumerate() {
            if point_rect_distance(me, b) <= range {
                out.obstacles.push(
                    ScanBox::from_world_aabb(
                        [b.x_min - p.x, b.y_min - p.y],
                        [b.x_max - p.x, b.y_max - p.y],
                        c,
                        s,
                    )
                    .with_wall(i >= n_obstacles),
                );
            }
        }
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

    /// Distance from `agent`'s centre to the nearest obstacle or wall, metres.
    pub fn obstacle_distance(&self, agent: usize) -> f32 {
        let p = self.pose(agent);
        self.boxes
            .iter()
            .map(|b| point_rect_distance([p.x, p.y], b))
            .fold(f32::INFINITY, f32::min)
    }

    /// The sensor scan of `agent`.
    pub fn scan(&self, agent: usize) -> Scan {
        let mut s = Scan::default();
        self.scan_into(agent, &mut s);
        s
    }
}

/// The Unity drive's velocity change for one step at `action`, world frame:
/// [`lcx_proto::drive::UNITY_DV_PER_STEP`] x (forward, right) turned by `rot`.
fn unity_dv(rot: Rotation, action: [f32; 3]) -> [f32; 2] {
    let (s, c) = (rot.sin(), rot.cos());
    let f = action[0] * lcx_proto::drive::UNITY_DV_PER_STEP;
    let l = -action[1] * lcx_proto::drive::UNITY_DV_PER_STEP;
    [c * f - s * l, s * f + c * l]
}

/// `a` in (-pi, pi].
fn wrap_angle(a: f32) -> f32 {
    let t = std::f32::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f32::consts::PI { r - t } else { r }
}

/// Live landmarks bucketed on a grid of cells at least as wide as the
/// widest query (the scan range), so a query reads 3 x 3 cells.
struct LandmarkGrid {
    cell: f32,
    x0: f32,
    y0: f32,
    nx: usize,
    ny: usize,
    cells: Vec<Vec<(u32, [f32; 2])>>,
}

impl LandmarkGrid {
    fn new(map: &MapFile, cell: f32) -> Self {
        let a = map.arena;
        let nx = ((a.width() + 2.0 * WALL_THICKNESS) / cell).ceil() as usize + 1;
        let ny = ((a.height() + 2.0 * WALL_THICKNESS) / cell).ceil() as usize + 1;
        let mut g = LandmarkGrid {
            cell,
            x0: a.x_min - WALL_THICKNESS,
            y0: a.y_min - WALL_THICKNESS,
            nx,
            ny,
            cells: vec![Vec::new(); nx * ny],
        };
        for l in map.landmarks.iter().filter(|l| !l.destroyed) {
            let (ix, iy) = g.key([l.x, l.y]);
            g.cells[iy * nx + ix].push((l.id, [l.x, l.y]));
        }
        g
    }
    fn key(&self, p: [f32; 2]) -> (usize, usize) {
        let ix = ((p[0] - self.x0) / self.cell)
            .floor()
            .clamp(0.0, (self.nx - 1) as f32) as usize;
        let iy = ((p[1] - self.y0) / self.cell)
            .floor()
            .clamp(0.0, (self.ny - 1) as f32) as usize;
        (ix, iy)
    }
    fn for_each_near(&self, p: [f32; 2], mut f: impl FnMut(u32, [f32; 2])) {
        let (ix, iy) = self.key(p);
        for y in iy.saturating_sub(1)..=(iy + 1).min(self.ny - 1) {
            for x in ix.saturating_sub(1)..=(ix + 1).min(self.nx - 1) {
                for &(id, q) in &self.cells[y * self.nx + x] {
                    f(id, q);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{ObstacleSpec, ScenarioConfig};
    use lcx_proto::sim_api::LandmarkInfo;

    fn small_map(obstacles: Vec<Rect>, landmarks: Vec<[f32; 2]>, starts: Vec<Pose>) -> MapFile {
        MapFile {
            seed: 0,
            arena: Rect {
                x_min: -50.0,
                y_min: -50.0,
                x_max: 50.0,
                y_max: 50.0,
            },
            landmark_mode: Default::default(),
            footprints: vec![15.0],
            destroy: 0.0,
            starts,
            landmarks: landmarks
                .iter()
                .enumerate()
                .map(|(i, p)| LandmarkInfo {
                    id: i as u32,
                    x: p[0],
                    y: p[1],
                    destroyed: false,
                })
                .collect(),
            obstacles,
        }
    }

    #[test]
    fn drives_forward_in_body_frame() {
        let map = small_map(
            vec![],
            vec![],
            vec![Pose {
                x: 0.0,
                y: 0.0,
                theta: std::f32::consts::FRAC_PI_2,
            }],
        );
        let mut w = World::new(map, WorldConfig::default());
        w.add_start_agents(1);
        w.set_action(0, [1.0, 0.0, 0.0]);
        for _ in 0..10 {
            w.decision_step(); // 1 s
        }
        let p = w.pose(0);
        // facing +y: forward moves +y at ~2 m/s (accel phase ~0.1 s)
        assert!(p.x.abs() < 0.05 && p.y > 1.7 && p.y < 2.05, "{p:?}");
        // right = -left: facing +y, right is +x
        w.set_action(0, [0.0, 1.0, 0.0]);
        for _ in 0..10 {
            w.decision_step();
        }
        let q = w.pose(0);
        assert!(q.x > 1.6 && (q.y - p.y).abs() < 0.3, "{q:?}");
        // rotate > 0 turns counter-clockwise, 300 deg/s
        w.set_action(0, [0.0, 0.0, 0.5]);
        w.decision_step();
        let r = w.pose(0);
        let dtheta = r.theta - q.theta;
        assert!(dtheta > 0.1 && dtheta < 0.27, "{dtheta}");
        assert_eq!(w.steps(), 105);
    }

    #[test]
    fn free_space_shortcut_matches_rapier() {
        let starts = vec![
            Pose {
                x: -20.0,
                y: 0.0,
                theta: 0.3,
            },
            Pose {
                x: 20.0,
                y: 10.0,
                theta: -2.0,
            },
        ];
        let map = small_map(vec![], vec![], starts);
        let mut fast = World::new(map.clone(), WorldConfig::default());
        let mut slow = World::new(
            map,
            WorldConfig {
                free_space_shortcut: false,
                ..Default::default()
            },
        );
        for w in [&mut fast, &mut slow] {
            w.add_start_agents(2);
        }
        for k in 0..30 {
            let a = [[1.0, 0.3, 0.8], [0.5, -1.0, -0.6]];
            for w in [&mut fast, &mut slow] {
                w.set_action(0, if k < 15 { a[0] } else { a[1] });
                w.set_action(1, a[1]);
                w.decision_step();
            }
        }
        assert!(fast.all_clear());
        assert_eq!(fast.steps(), slow.steps());
        for i in 0..2 {
            let (p, q) = (fast.pose(i), slow.pose(i));
            assert!(
                (p.x - q.x).abs() < 2e-3 && (p.y - q.y).abs() < 2e-3,
                "{p:?} {q:?}"
            );
            let dt = (p.theta - q.theta).sin().abs();
            assert!(dt < 1e-3, "{p:?} {q:?}");
        }
    }

    #[test]
    fn wall_contact_is_reported_and_blocks() {
        let map = small_map(
            vec![],
            vec![],
            vec![Pose {
                x: 45.0,
                y: 0.0,
                theta: 0.0,
            }],
        );
        let mut w = World::new(map, WorldConfig::default());
        w.add_start_agents(1);
        w.set_action(0, [1.0, 0.0, 0.0]);
        for _ in 0..30 {
            w.decision_step();
        }
        let p = w.pose(0);
        assert!(p.x <= 49.05 && p.x > 48.5, "{p:?}");
        let ev = w.drain_events(0);
        assert_eq!(ev.len(), 1, "{ev:?}");
        assert_eq!(ev[0].with, ContactWith::Wall);
        assert!(w.drain_events(0).is_empty());
    }

    #[test]
    fn obstacle_and_agent_contacts() {
        let map = small_map(
            vec![Rect {
                x_min: 10.0,
                y_min: -5.0,
                x_max: 20.0,
                y_max: 5.0,
            }],
            vec![],
            vec![
                Pose {
                    x: 5.0,
                    y: 0.0,
                    theta: 0.0,
                },
                Pose {
                    x: -5.0,
                    y: 0.0,
                    theta: 0.0,
                },
                Pose {
                    x: -9.0,
                    y: 0.0,
                    theta: 0.0,
                },
            ],
        );
        let mut w = World::new(map, WorldConfig::default());
        w.add_start_agents(3);
        w.set_action(0, [1.0, 0.0, 0.0]);
        w.set_action(2, [1.0, 0.0, 0.0]);
        for _ in 0..30 {
            w.decision_step();
        }
        assert!(w.pose(0).x < 9.05);
        let e0 = w.drain_events(0);
        assert!(e0.iter().any(|e| e.with == ContactWith::Obstacle), "{e0:?}");
        let e2 = w.drain_events(2);
        assert!(e2.iter().any(|e| e.with == ContactWith::Agent(1)), "{e2:?}");
        let e1 = w.drain_events(1);
        assert!(e1.iter().any(|e| e.with == ContactWith::Agent(2)), "{e1:?}");
    }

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
        let mut w = World::new(map, WorldConfig::default());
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
        let mut w = World::new(map, WorldConfig::default());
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
        let mut w = World::new(map, WorldConfig::default());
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

    #[test]
    fn generated_world_runs() {
        let map = MapFile::generate(&ScenarioConfig {
            seed: 5,
            obstacles: ObstacleSpec::Count(10),
            ..Default::default()
        })
        .unwrap();
        let mut w = World::new(map, WorldConfig::default());
        w.add_start_agents(4);
        for k in 0..4 {
            w.set_action(k, [1.0, 0.3, 0.1]);
        }
        for _ in 0..20 {
            w.decision_step();
        }
        for k in 0..4 {
            let s = w.scan(k);
            assert!(!s.landmarks.is_empty());
        }
    }
}
