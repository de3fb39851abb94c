//! The three-stage training curriculum of docs/design.md#8-curriculum.
//!
//! Stages are equal in length, measured in decisions (the env's
//! `total_decisions`, summed over worlds):
//! 1. no obstacles, no destruction;
//! 2. random obstacles: 1 at the start of the stage, +1 every `n_o` finished
//!    episodes (up to `max_obstacles`);
//! 3. as stage 2 (the obstacle count keeps growing), plus destruction: p_l
//!    starts at `p_start`, +`p_step` every `n_l` finished episodes (up to
//!    `p_max`), and goes back to `p_start` whenever the obstacle count goes up.
//!
//! Episode counters restart at each stage boundary.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurriculumConfig {
    /// Length of each stage in decisions.
    pub stage_decisions: u64,
    /// Episodes between obstacle increments (n_o).
    pub n_o: u64,
    /// Episodes between p_l increments (n_l).
    pub n_l: u64,
    pub max_obstacles: usize,
    pub p_start: f32,
    pub p_step: f32,
    pub p_max: f32,
}

impl Default for CurriculumConfig {
    fn default() -> Self {
        CurriculumConfig {
            stage_decisions: 1_000_000,
            n_o: 25,
            n_l: 5,
            max_obstacles: 15,
            p_start: 0.05,
            p_step: 0.05,
            p_max: 0.5,
        }
    }
}

/// What the next episodes should look like.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StageParams {
    /// 1, 2 or 3.
    pub stage: u8,
    pub obstacles: usize,
    pub destroy: f32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Curriculum {
    cfg: CurriculumConfig,
    params: StageParams,
    /// Finished episodes since the obstacle count last changed (or the stage began).
    since_obstacle: u64,
    /// Finished episodes since p_l last changed.
    since_destroy: u64,
    /// Finished episodes in total.
    episodes: u64,
}

impl Curriculum {
    pub fn new(cfg: CurriculumConfig) -> Self {
        Curriculum {
            cfg,
            params: StageParams {
                stage: 1,
                obstacles: 0,
                destroy: 0.0,
            },
            since_obstacle: 0,
            since_destroy: 0,
            episodes: 0,
        }
    }

    pub fn config(&self) -> &CurriculumConfig {
        &self.cfg
    }

    /// Parameters for episodes starting now.
    pub fn current(&self) -> StageParams {
        self.params
    }

    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// Move to the stage that `total_decisions` falls in (without counting an episode).
    pub fn advance_to(&mut self, total_decisions: u64) -> StageParams {
        let stage = (1 + total_decisions / self.cfg.stage_decisions.max(1)).min(3) as u8;
        while self.params.stage < stage {
            self.params.stage += 1;
            self.since_obstacle = 0;
            self.since_destroy = 0;
            match self.params.stage {
                2 => {
                    self.params.obstacles = 1.min(self.cfg.max_obstacles);
                    self.params.destroy = 0.0;
                }
                _ => {
                    self.params.destroy = self.cfg.p_start;
                }
            }
        }
        self.params
    }

    /// Report a finished episode; `total_decisions` is the trainer's clock.
    /// Returns the parameters for the next episodes.
    pub fn episode_finished(&mut self, total_decisions: u64) -> StageParams {
        self.episodes += 1;
        let before = self.params.stage;
        self.advance_to(total_decisions);
        if self.params.stage != before {
            // the episode belonged to the previous stage
            return self.params;
        }
        if self.params.stage >= 2 {
            self.since_obstacle += 1;
            if self.since_obstacle >= self.cfg.n_o && self.params.obstacles < self.cfg.max_obstacles
            {
                self.params.obstacles += 1;
                self.since_obstacle = 0;
                if self.params.stage == 3 {
                    self.params.destroy = self.cfg.p_start;
                    self.since_destroy = 0;
                    return self.params;
                }
            }
        }
        if self.params.stage == 3 {
            self.since_destroy += 1;
            if self.since_destroy >= self.cfg.n_l {
                self.params.destroy = (self.params.destroy + self.cfg.p_step).min(self.cfg.p_max);
                self.since_destroy = 0;
            }
        }
        self.params
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cur() -> Curriculum {
        Curriculum::new(CurriculumConfig {
            stage_decisions: 1000,
            ..Default::default()
        })
    }

    #[test]
    fn stage_1_is_empty() {
        let mut c = cur();
        for _ in 0..100 {
            let p = c.episode_finished(500);
            assert_eq!(
                p,
                StageParams {
                    stage: 1,
                    obstacles: 0,
                    destroy: 0.0
                }
            );
        }
    }

    #[test]
    fn stage_2_adds_an_obstacle_every_25_episodes() {
        let mut c = cur();
        assert_eq!(c.advance_to(1000).obstacles, 1);
        for i in 1..=24 {
            assert_eq!(c.episode_finished(1000 + i).obstacles, 1);
        }
        assert_eq!(c.episode_finished(1025).obstacles, 2);
        for i in 0..25 {
            c.episode_finished(1100 + i);
        }
        let p = c.current();
        assert_eq!((p.stage, p.obstacles, p.destroy), (2, 3, 0.0));
    }

    #[test]
    fn stage_3_destruction_schedule_and_reset() {
        let mut c = cur();
        c.advance_to(1000);
        for i in 0..30 {
            c.episode_finished(1000 + i); // 30 episodes: 2 obstacles, 5 since
        }
        assert_eq!(c.current().obstacles, 2);
        let p = c.advance_to(2000);
        assert_eq!((p.stage, p.obstacles), (3, 2));
        assert!((p.destroy - 0.05).abs() < 1e-6);
        // every 5 episodes +0.05
        for _ in 0..5 {
            c.episode_finished(2001);
        }
        assert!((c.current().destroy - 0.10).abs() < 1e-6);
        for _ in 0..10 {
            c.episode_finished(2002);
        }
        assert!((c.current().destroy - 0.20).abs() < 1e-6);
        // obstacles go up at 25 episodes into the stage: p_l back to 0.05
        for _ in 0..9 {
            c.episode_finished(2003);
        }
        assert_eq!(c.current().obstacles, 2);
        let p = c.episode_finished(2004);
        assert_eq!(p.obstacles, 3);
        assert!((p.destroy - 0.05).abs() < 1e-6);
        // stays in stage 3 forever
        assert_eq!(c.episode_finished(1_000_000).stage, 3);
    }

    #[test]
    fn caps() {
        let mut c = Curriculum::new(CurriculumConfig {
            stage_decisions: 10,
            n_o: 1,
            n_l: 1,
            max_obstacles: 3,
            p_max: 0.2,
            ..Default::default()
        });
        c.advance_to(20);
        for _ in 0..50 {
            c.episode_finished(30);
        }
        let p = c.current();
        assert_eq!(p.obstacles, 3);
        assert!((p.destroy - 0.2).abs() < 1e-6);
    }
}
