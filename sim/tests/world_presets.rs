//! The two drives and the two scan reaches of `WorldConfig`
//! (docs/design.md#3-world): the Unity drive's speed, kinematic turn and
//! real collisions; the free-space shortcut reproducing rapier with it; a
//! GridSensor-wide scan that still observes only within 15 m.

use lcx_proto::drive::{Drive, MAX_YAW_RATE};
use lcx_proto::grid_sensor::{EncoderLayout, GRID_SCAN_RANGE};
use lcx_proto::sim_api::{LandmarkInfo, Pose, Rect};
use lcx_sim::scenario::MapFile;
use lcx_sim::{World, WorldConfig};

fn map(half: f32, obstacles: Vec<Rect>, landmarks: &[[f32; 2]], starts: Vec<Pose>) -> MapFile {
    MapFile {
        seed: 0,
        arena: Rect {
            x_min: -half,
            y_min: -half,
            x_max: half,
            y_max: half,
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

fn pose(x: f32, y: f32, theta: f32) -> Pose {
    Pose { x, y, theta }
}

/// The Unity drive with the `lcx` layout's 15 m scan.
fn unity() -> WorldConfig {
    WorldConfig {
        drive: Drive::Unity,
        ..WorldConfig::bounded()
    }
}

#[test]
fn the_unity_drive_reaches_its_cruise_speed_and_turns_kinematically() {
    let m = map(1000.0, vec![], &[], vec![pose(-900.0, 0.0, 0.0)]);
    let mut w = World::new(m, unity());
    w.add_start_agents(1);
    w.set_action(0, [1.0, 0.0, 0.0]);
    for _ in 0..40 {
        w.decision_step();
    }
    let a = w.pose(0);
    w.decision_step();
    let b = w.pose(0);
    let speed = (b.x - a.x) / 0.1;
    let cruise = Drive::Unity.cruise_speed();
    assert!(
        (speed - cruise).abs() < 0.05 * cruise,
        "{speed} vs {cruise}"
    );
    assert!(b.y.abs() < 1e-3 && b.theta.abs() < 1e-6, "{b:?}");
    // the bounded drive would have gone 2 m/s
    assert!(b.x - (-900.0) > 100.0, "{b:?}");
    // rotate 0.5 for one decision turns exactly 0.5 x 300 deg/s x 0.1 s
    w.set_action(0, [0.0, 0.0, 0.5]);
    w.decision_step();
    let c = w.pose(0);
    assert!((c.theta - 0.5 * MAX_YAW_RATE * 0.1).abs() < 1e-4, "{c:?}");
    // right = -left: facing +x, right is -y; the velocity turns slowly (drag)
    w.set_action(0, [0.0, 1.0, 0.0]);
    let before = w.pose(0);
    for _ in 0..40 {
        w.decision_step();
    }
    assert!(w.pose(0).y < before.y - 10.0, "{:?}", w.pose(0));
}

#[test]
fn with_the_unity_drive_the_free_space_shortcut_matches_rapier() {
    let starts = vec![pose(-200.0, 0.0, 0.3), pose(200.0, 100.0, -2.0)];
    let m = map(1000.0, vec![], &[], starts);
    let mut fast = World::new(m.clone(), unity());
    let mut slow = World::new(
        m,
        WorldConfig {
            free_space_shortcut: false,
            ..unity()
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
    assert_eq!(fast.decision_counts(), (30, 30));
    assert_eq!(slow.decision_counts(), (30, 0));
    assert_eq!(fast.steps(), slow.steps());
    // over paths of about 100 m, rapier's and the closed form's rounding
    // part by about 1e-4 of the distance
    for i in 0..2 {
        let (p, q) = (fast.pose(i), slow.pose(i));
        assert!(
            (p.x - q.x).abs() < 3e-2 && (p.y - q.y).abs() < 3e-2,
            "{p:?} {q:?}"
        );
        assert!((p.theta - q.theta).sin().abs() < 1e-3, "{p:?} {q:?}");
    }
}

#[test]
fn at_unity_speed_a_wall_still_stops_the_agent_and_is_reported() {
    let m = map(50.0, vec![], &[], vec![pose(0.0, 0.0, 0.0)]);
    for shortcut in [true, false] {
        let mut w = World::new(
            m.clone(),
            WorldConfig {
                free_space_shortcut: shortcut,
                ..unity()
            },
        );
        w.add_start_agents(1);
        w.set_action(0, [1.0, 0.0, 0.0]);
        for _ in 0..40 {
            w.decision_step();
            assert!(w.pose(0).x < 49.2, "through the wall: {:?}", w.pose(0));
        }
        assert!(w.collision_count(0) >= 1);
        assert!(w.pose(0).x > 45.0, "{:?}", w.pose(0));
    }
}

#[test]
fn a_gridsensor_scan_reaches_the_square_but_observes_within_15_m() {
    let landmarks = [[10.0, 0.0], [20.0, 0.0], [0.0, 21.5], [30.0, 0.0]];
    let starts = vec![pose(0.0, 0.0, 0.0), pose(-18.0, 12.0, 1.0)];
    let m = map(100.0, vec![], &landmarks, starts);
    let wide = WorldConfig {
        encoder: EncoderLayout::GridSensor,
        ..WorldConfig::bounded()
    };
    let mut w = World::new(m.clone(), wide);
    w.add_start_agents(2);
    let s = w.scan(0);
    let mut ids: Vec<u32> = s.landmarks.iter().map(|l| l.id).collect();
    ids.sort();
    assert_eq!(ids, [0, 1, 2], "30 m is past {GRID_SCAN_RANGE} m");
    let sight: Vec<u32> = s.visible_ids();
    assert_eq!(sight, [0], "only the landmark within 15 m is observed");
    // the other agent, 21.6 m away, is in the scan with its heading
    assert_eq!(s.agents.len(), 1);
    assert_eq!(s.agent_headings.len(), 1);
    assert!((s.agent_headings[0] - 1.0).abs() < 1e-5);

    let mut narrow = World::new(m, WorldConfig::bounded());
    narrow.add_start_agents(2);
    let s = narrow.scan(0);
    assert_eq!(s.landmarks.len(), 1);
    assert!(s.agents.is_empty());
}
