use std::time::Instant;

use lcx_proto::sim_api::{Pose, Rect};

use super::reach::reaches;
use super::*;
use crate::geom::segment_hits_rect;
use crate::scenario::{MapFile, ObstacleSpec, ScenarioConfig};
use crate::world::WorldConfig;

/// A small deterministic generator (the tests need no statistics from it).
struct Lcg(u64);

impl Lcg {
    fn unit(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }

    fn within(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }
}

#[test]
fn reach_is_the_model_of_the_distance_and_every_crossing() {
    let mut rng = Lcg(11);
    let obstacles: Vec<Rect> = (0..30)
        .map(|_| {
            let (x, y) = (rng.within(-90.0, 90.0), rng.within(-90.0, 90.0));
            let (w, h) = (rng.within(1.0, 20.0), rng.within(1.0, 20.0));
            Rect {
                x_min: x,
                y_min: y,
                x_max: x + w,
                y_max: y + h,
            }
        })
        .collect();
    for (range_m, obstacle_factor) in [
        (Some(60.0), 0.5),
        (Some(60.0), 0.0),
        (Some(60.0), 1.0),
        (Some(200.0), 0.8),
        (None, 0.0),
    ] {
        let settings = RadioSettings {
            range_m,
            obstacle_factor,
            ..RadioSettings::default()
        };
        let mut agree = [0usize; 2];
        for _ in 0..4000 {
            let a = [rng.within(-100.0, 100.0), rng.within(-100.0, 100.0)];
            let b = [rng.within(-100.0, 100.0), rng.within(-100.0, 100.0)];
            let crossings = obstacles
                .iter()
                .filter(|o| segment_hits_rect(a, b, o))
                .count() as u32;
            let distance = (b[0] - a[0]).hypot(b[1] - a[1]);
            let want = settings.in_reach(distance, crossings);
            assert_eq!(reaches(&settings, &obstacles, a, b), want, "{a:?} {b:?}");
            agree[usize::from(want)] += 1;
        }
        if range_m == Some(60.0) && obstacle_factor < 1.0 {
            assert!(
                agree.iter().all(|&n| n > 100),
                "both outcomes seen: {agree:?}"
            );
        }
    }
}

fn slot(live: bool) -> AgentSlot {
    AgentSlot {
        name: None,
        last_seen: Instant::now(),
        live,
        due: 0,
        wake: None,
        in_flight: 0,
        claimed: true,
    }
}

/// A paper-size world (480 m x 240 m, 40 obstacles) with `n` robots at
/// random places, and its radio with range `range_m`.
fn crowd(n: usize, range_m: Option<f32>) -> (World, Vec<AgentSlot>, Radio) {
    let map = MapFile::generate(&ScenarioConfig {
        seed: 3,
        obstacles: ObstacleSpec::Count(40),
        agents: n.min(64),
        ..ScenarioConfig::default()
    })
    .unwrap();
    let arena = map.arena;
    let mut world = World::new(map, WorldConfig::default());
    let mut rng = Lcg(n as u64);
    for _ in 0..n {
        world.add_agent(Pose {
            x: rng.within(arena.x_min, arena.x_max),
            y: rng.within(arena.y_min, arena.y_max),
            theta: 0.0,
        });
    }
    let settings = RadioSettings {
        range_m,
        ..RadioSettings::default()
    };
    let mut radio = Radio::new(settings, 3);
    for i in 0..n {
        radio.claim(i, 0);
    }
    (world, (0..n).map(|_| slot(true)).collect(), radio)
}

/// The radio's cost per tick: the reach table, one digest per robot
/// delivered to every robot in reach, and every robot's answer. Printed
/// (`--nocapture`, best in `--release`), not asserted.
#[test]
fn the_radio_per_tick_at_4_and_64_robots() {
    for n in [4, 64] {
        for range in [Some(40.0), None] {
            let (world, agents, mut radio) = crowd(n, range);
            let ticks = 200u64;
            let started = Instant::now();
            let mut frames = 0;
            for t in 0..ticks {
                for i in 0..n {
                    let m = vec![TeamMessage::Digest {
                        have: vec![[i as u64, t + 1]].into(),
                    }];
                    radio.send(i, t, m, &[40]);
                }
                radio.deliver(&world, &agents, t + 1);
                for i in 0..n {
                    frames += radio.inbox(&world, &agents, i, t + 1).frames.len();
                }
            }
            let per_tick = started.elapsed().as_secs_f64() / ticks as f64;
            let links = radio.state(&world, &agents, ticks).links.len();
            let started = Instant::now();
            for t in ticks + 1..=2 * ticks {
                radio.ensure_reach(&world, &agents, t);
            }
            let table = started.elapsed().as_secs_f64() / ticks as f64;
            println!(
                "radio, {n} robots, range {range:?}: {:.1} us per tick ({links} links, \
                 {:.0} frames per tick), of which the reach table {:.1} us",
                per_tick * 1e6,
                frames as f64 / ticks as f64,
                table * 1e6
            );
        }
    }
}

#[test]
fn an_agent_off_the_air_neither_hears_nor_is_heard() {
    let (world, mut agents, mut radio) = crowd(4, None);
    agents[2].live = false;
    radio.live_changed();
    radio.send(
        0,
        0,
        vec![TeamMessage::Digest {
            have: vec![].into(),
        }],
        &[20],
    );
    radio.deliver(&world, &agents, 1);
    let heard: Vec<_> = (0..4)
        .map(|i| radio.inbox(&world, &agents, i, 1))
        .map(|b| (b.heard, b.frames.len()))
        .collect();
    assert_eq!(
        heard,
        vec![
            (vec![1, 3], 0),
            (vec![0, 3], 1),
            (vec![], 0),
            (vec![0, 1], 1)
        ]
    );
    assert_eq!(radio.state(&world, &agents, 1).counters.contacts, 3);
}
