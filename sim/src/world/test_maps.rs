//! Small hand-made maps for the world's unit tests.

use lcx_proto::sim_api::{LandmarkInfo, Pose, Rect};

use crate::scenario::MapFile;

/// A 100 m x 100 m arena centred on the origin with these obstacles,
/// landmarks (ids in order) and start poses.
pub(super) fn small_map(
    obstacles: Vec<Rect>,
    landmarks: Vec<[f32; 2]>,
    starts: Vec<Pose>,
) -> MapFile {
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
