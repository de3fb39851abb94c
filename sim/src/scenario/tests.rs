//! Scenario generation: landmark counts, determinism, the occupancy
//! target, the LPA invariant and the map file round trip.

use super::*;
use crate::geom::{point_rect_distance, rects_overlap};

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
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    assert!(
        v["landmarks"].is_array()
            && v["obstacles"].is_array()
            && v["arena"].is_object()
            && v["seed"].is_u64()
    );
    std::fs::remove_dir_all(&dir).ok();
}
