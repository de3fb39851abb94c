//! One physics step: the drive's command written into each agent's body,
//! rapier's pipeline, and the contacts that started during it.

use std::sync::Mutex;

use lcx_proto::drive::{Drive, MAX_SPEED, MAX_YAW_RATE, unity_velocity_step};
use lcx_proto::sim_api::{CollisionEvent, ContactWith};
use rapier2d::prelude::*;

use super::World;

/// Collider tags (`user_data`): the kind in bits 64..66, an agent's index
/// in the low 32 bits.
pub(super) const TAG_WALL: u128 = 1 << 64;
pub(super) const TAG_OBSTACLE: u128 = 2 << 64;
pub(super) const TAG_AGENT: u128 = 3 << 64;

/// Collects contact starts during a physics step.
#[derive(Default)]
pub(super) struct Collector {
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

impl World {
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
}

/// The Unity drive's velocity change for one step at `action`, world frame:
/// [`lcx_proto::drive::UNITY_DV_PER_STEP`] x (forward, right) turned by `rot`.
pub(super) fn unity_dv(rot: Rotation, action: [f32; 3]) -> [f32; 2] {
    let (s, c) = (rot.sin(), rot.cos());
    let f = action[0] * lcx_proto::drive::UNITY_DV_PER_STEP;
    let l = -action[1] * lcx_proto::drive::UNITY_DV_PER_STEP;
    [c * f - s * l, s * f + c * l]
}

#[cfg(test)]
mod tests {
    use lcx_proto::sim_api::{ContactWith, Pose, Rect};

    use crate::scenario::{MapFile, ObstacleSpec, ScenarioConfig};
    use crate::world::test_maps::small_map;
    use crate::world::{World, WorldConfig};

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
        let mut w = World::new(map, WorldConfig::bounded());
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
        let mut w = World::new(map, WorldConfig::bounded());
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
        let mut w = World::new(map, WorldConfig::bounded());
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
    fn generated_world_runs() {
        let map = MapFile::generate(&ScenarioConfig {
            seed: 5,
            obstacles: ObstacleSpec::Count(10),
            ..Default::default()
        })
        .unwrap();
        let mut w = World::new(map, WorldConfig::bounded());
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
