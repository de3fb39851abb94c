//! The free-space shortcut ([`super::WorldConfig::free_space_shortcut`]):
//! when no agent can reach a box or another agent within the next decision,
//! no contact can start in it, so the drive law is integrated in closed form
//! instead of running rapier's pipeline `decision_steps` times.

use lcx_proto::drive::{Drive, MAX_SPEED, MAX_YAW_RATE, unity_velocity_step};
use lcx_proto::sensor::AGENT_RADIUS;
use rapier2d::prelude::*;

use super::World;
use super::physics::unity_dv;
use crate::geom::point_rect_distance;

impl World {
    /// Whether no agent can touch anything during the next decision.
    pub(super) fn all_clear(&self) -> bool {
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
    pub(super) fn free_steps(&mut self, n: u32) {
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
}

#[cfg(test)]
mod tests {
    use lcx_proto::sim_api::Pose;

    use crate::world::test_maps::small_map;
    use crate::world::{World, WorldConfig};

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
        let mut fast = World::new(map.clone(), WorldConfig::bounded());
        let mut slow = World::new(
            map,
            WorldConfig {
                free_space_shortcut: false,
                ..WorldConfig::bounded()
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
}
