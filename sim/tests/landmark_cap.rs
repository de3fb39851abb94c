//! The per-observation landmark cap (`MAX_OBSERVATION_LANDMARKS`) must fit
//! the sensor: on the default maps no point of the arena has more
//! landmarks within the sensor's 15 m than half the cap, so an honest
//! observation is never cut short, while one request's work stays bounded.

use lcx_proto::complex::MAX_OBSERVATION_LANDMARKS;
use lcx_proto::sensor::SENSOR_RANGE;
use lcx_sim::{LandmarkMode, MapFile, ObstacleSpec, ScenarioConfig};

/// Most landmarks within `SENSOR_RANGE` of any point of a 1 m grid over the
/// arena (line of sight ignored: an upper bound on one observation).
fn densest_disk(map: &MapFile) -> usize {
    let a = map.arena;
    let r2 = SENSOR_RANGE * SENSOR_RANGE;
    let mut best = 0;
    let mut y = a.y_min;
    while y <= a.y_max {
        let mut x = a.x_min;
        while x <= a.x_max {
            let n = map
                .landmarks
                .iter()
                .filter(|l| (l.x - x).powi(2) + (l.y - y).powi(2) <= r2)
                .count();
            best = best.max(n);
            x += 1.0;
        }
        y += 1.0;
    }
    best
}

#[test]
fn the_landmark_cap_is_twice_the_densest_sensor_disk_of_the_default_maps() {
    let mut densest = 0;
    for (mode, footprints) in [
        (LandmarkMode::GridUnion, vec![20.0, 23.0, 15.0]),
        (LandmarkMode::Lpa, vec![50.0, 23.0, 15.0]),
    ] {
        for obstacles in [ObstacleSpec::Count(0), ObstacleSpec::Count(10)] {
            let map = MapFile::generate(&ScenarioConfig {
                landmark_mode: mode,
                footprints: footprints.clone(),
                obstacles,
                ..ScenarioConfig::default()
            })
            .unwrap();
            let n = densest_disk(&map);
            println!("{mode:?} {obstacles:?}: at most {n} landmarks within {SENSOR_RANGE} m");
            densest = densest.max(n);
        }
    }
    assert!(
        2 * densest <= MAX_OBSERVATION_LANDMARKS,
        "a sensor disk holds up to {densest} landmarks: the cap {MAX_OBSERVATION_LANDMARKS} would cut honest observations"
    );
}
