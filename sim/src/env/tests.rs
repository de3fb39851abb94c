//! The batched environment: shapes, determinism over thread counts,
//! rewards, detected sets, contacts, completion, autoreset, truncation and
//! the curriculum.

use super::*;

fn cfg(worlds: usize, obstacles: usize) -> EnvConfig {
    EnvConfig {
        worlds,
        agents: 4,
        scenario: ScenarioConfig {
            obstacles: ObstacleSpec::Count(obstacles),
            ..Default::default()
        },
        world: WorldConfig::bounded(),
        ..Default::default()
    }
}

#[test]
fn shapes_and_determinism() {
    let mut a = BatchedEnv::new(cfg(3, 5)).unwrap();
    let mut b = BatchedEnv::new(EnvConfig {
        threads: 2,
        ..cfg(3, 5)
    })
    .unwrap();
    a.reset(11).unwrap();
    b.reset(11).unwrap();
    assert_eq!(a.observations().len(), 3 * 4 * OBS_LEN);
    let acts: Vec<AgentAction> = (0..12)
        .map(|i| AgentAction {
            motion: [1.0, 0.1 * i as f32 - 0.5, 0.2],
            observe: i % 3 == 0,
        })
        .collect();
    for _ in 0..20 {
        a.step(&acts).unwrap();
        b.step(&acts).unwrap();
        assert_eq!(a.observations(), b.observations());
        assert_eq!(a.rewards(), b.rewards());
    }
    assert_eq!(a.info(0), b.info(0));
    assert!(a.info(0).observations > 0);
    assert!(a.observations().iter().any(|v| *v != 0.0));
}

#[test]
fn observe_rewards_and_detected_set() {
    let mut env = BatchedEnv::new(cfg(1, 0)).unwrap();
    env.reset(3).unwrap();
    // agent 0 observes; the others stay idle
    let mut acts = vec![AgentAction::default(); 4];
    acts[0].observe = true;
    let visible: Vec<u32> = env.scan(0, 0).visible_ids();
    assert!(!visible.is_empty());
    env.step(&acts).unwrap();
    let k = visible.len() as f32;
    let c1 = k * (k - 1.0) / 2.0;
    let c2 = k * (k - 1.0) * (k - 2.0) / 6.0;
    let want = k + 1.5 * c1 + 2.0 * c2 - 2.0;
    assert!(
        (env.rewards()[0] - want).abs() < 1e-3,
        "{} vs {want}",
        env.rewards()[0]
    );
    assert_eq!(env.rewards()[1], 0.0);
    assert!((env.group_rewards()[0] + 1.0).abs() < 1e-6);
    for &id in &visible {
        assert!(env.detected(0, 0, id));
        assert!(!env.detected(0, 1, id)); // agent 1 has not synced
    }
    // channel 3 of agent 0's grid now shows them
    let obs0 = &env.observations()[..OBS_LEN];
    assert!(obs0[3 * 900..].contains(&1.0));
    // observing again the same set adds nothing: only the comm cost
    env.step(&acts).unwrap();
    assert_eq!(env.rewards()[0], -2.0);
    assert_eq!(env.info(0).observations, 2);
}

#[test]
fn collisions_cost() {
    let mut env = BatchedEnv::new(cfg(1, 0)).unwrap();
    // agent 0 starts 5 m from the walls facing the centre: back up into the corner
    let acts: Vec<AgentAction> = (0..4)
        .map(|i| AgentAction {
            motion: if i == 0 { [-1.0, 0.0, 0.0] } else { [0.0; 3] },
            observe: false,
        })
        .collect();
    let mut total = 0.0;
    for _ in 0..40 {
        env.step(&acts).unwrap();
        total += env.rewards()[0];
    }
    assert!(total <= -5.0, "{total}");
    assert!(env.info(0).collisions >= 1);
}

#[test]
fn completion_terminates_and_autoresets() {
    // tiny arena: one observation sees everything
    let mut c = cfg(1, 0);
    c.scenario.arena = lcx_proto::sim_api::Rect {
        x_min: -12.0,
        y_min: -12.0,
        x_max: 12.0,
        y_max: 12.0,
    };
    c.scenario.footprints = vec![6.0];
    let mut env = BatchedEnv::new(c).unwrap();
    env.reset(1).unwrap();
    let obs_all: Vec<AgentAction> = (0..4)
        .map(|_| AgentAction {
            motion: [0.0; 3],
            observe: true,
        })
        .collect();
    let mut done = false;
    for _ in 0..3 {
        env.step(&obs_all).unwrap();
        if env.terminations()[0] {
            done = true;
            break;
        }
    }
    assert!(done, "{:?}", env.info(0));
    assert!(env.group_rewards()[0] > 4000.0);
    env.step(&obs_all).unwrap();
    assert!(env.info(0).reset);
    assert_eq!(env.info(0).episode, 1);
    assert_eq!(env.info(0).observations, 0);
    assert!(!env.terminations()[0]);
}

#[test]
fn env_is_send() {
    fn send<T: Send>() {}
    send::<BatchedEnv>();
}

#[test]
fn curriculum_drives_new_episodes() {
    use crate::curriculum::CurriculumConfig;
    let mut c = cfg(2, 0);
    c.max_steps = 10; // every episode ends after 2 decisions
    let mut env = BatchedEnv::new(c).unwrap();
    env.set_curriculum(Some(Curriculum::new(CurriculumConfig {
        stage_decisions: 20,
        n_o: 2,
        ..Default::default()
    })));
    let acts = vec![AgentAction::default(); 8];
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..60 {
        env.step(&acts).unwrap();
        seen.insert(env.info(0).obstacles);
    }
    let cur = env.curriculum().unwrap().current();
    assert_eq!(cur.stage, 3);
    assert!(cur.obstacles >= 3, "{cur:?}");
    assert!(
        seen.contains(&0) && seen.contains(&1) && seen.contains(&2),
        "{seen:?}"
    );
    assert!(env.curriculum().unwrap().episodes() >= 20);
}

#[test]
fn truncation() {
    let mut c = cfg(2, 0);
    c.max_steps = 50;
    let mut env = BatchedEnv::new(c).unwrap();
    let acts = vec![AgentAction::default(); 8];
    for _ in 0..9 {
        env.step(&acts).unwrap();
        assert!(!env.truncations()[0]);
    }
    env.step(&acts).unwrap();
    assert!(env.truncations()[0] && env.truncations()[1]);
    assert!(!env.terminations()[0]);
}
