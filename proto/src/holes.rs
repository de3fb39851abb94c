//! How many holes the world's free space has: what the landmark complex's b1
//! should come to once the map is complete.
//!
//! Obstacles are axis-aligned boxes inside the arena. Boxes that overlap or
//! touch form one solid piece; a piece that touches the arena's outer wall
//! is part of the boundary and makes no hole; every other piece is one hole
//! in the free space (b1 of a planar region = its bounded obstacle pieces).
//!
//! Two pieces closer than a robot's width are counted as two holes, though no
//! robot passes between them and the complex will likely see one; that is a
//! property of the complex worth measuring, not of this count.

use serde::{Deserialize, Serialize};

use crate::sim_api::Rect;

/// Boxes closer than this (metres) count as touching: map files store
/// coordinates as f32, and generated boxes placed edge to edge may not meet
/// exactly.
pub const TOUCH_TOLERANCE_M: f32 = 1e-3;

/// The obstacles of a world and the holes they make.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObstacleTopology {
    /// Obstacle boxes.
    pub obstacles: u64,
    /// Boxes that touch the arena's outer wall (their pieces make no hole).
    pub wall_touching: u64,
    /// Pieces of touching boxes, none of which touches the outer wall: the
    /// free space's holes, the b1 a complete map should have.
    pub holes: u64,
}

/// Counts the holes `obstacles` make in `arena`.
pub fn obstacle_topology(arena: &Rect, obstacles: &[Rect]) -> ObstacleTopology {
    let n = obstacles.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for i in 0..n {
        for j in i + 1..n {
            if touch(&obstacles[i], &obstacles[j]) {
                let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                parent[a] = b;
            }
        }
    }
    let at_wall: Vec<bool> = obstacles.iter().map(|o| touches_wall(arena, o)).collect();
    let mut piece_at_wall = vec![false; n];
    for (i, &wall) in at_wall.iter().enumerate() {
        if wall {
            let r = root(&mut parent, i);
            piece_at_wall[r] = true;
        }
    }
    let holes = (0..n)
        .filter(|&i| root(&mut parent, i) == i && !piece_at_wall[i])
        .count();
    ObstacleTopology {
        obstacles: n as u64,
        wall_touching: at_wall.iter().filter(|&&w| w).count() as u64,
        holes: holes as u64,
    }
}

/// Closed boxes that overlap or meet (within the tolerance).
fn touch(a: &Rect, b: &Rect) -> bool {
    let t = TOUCH_TOLERANCE_M;
    a.x_min <= b.x_max + t
        && b.x_min <= a.x_max + t
        && a.y_min <= b.y_max + t
        && b.y_min <= a.y_max + t
}

/// A box that reaches (or crosses) the arena's boundary.
fn touches_wall(arena: &Rect, o: &Rect) -> bool {
    let t = TOUCH_TOLERANCE_M;
    o.x_min <= arena.x_min + t
        || o.y_min <= arena.y_min + t
        || o.x_max >= arena.x_max - t
        || o.y_max >= arena.y_max - t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(x_min: f32, y_min: f32, x_max: f32, y_max: f32) -> Rect {
        Rect {
            x_min,
            y_min,
            x_max,
            y_max,
        }
    }

    const ARENA: Rect = Rect {
        x_min: 0.0,
        y_min: 0.0,
        x_max: 100.0,
        y_max: 50.0,
    };

    #[test]
    fn free_standing_boxes_are_one_hole_each() {
        let t = obstacle_topology(
            &ARENA,
            &[rect(10.0, 10.0, 15.0, 15.0), rect(40.0, 20.0, 45.0, 30.0)],
        );
        assert_eq!(
            t,
            ObstacleTopology {
                obstacles: 2,
                wall_touching: 0,
                holes: 2
            }
        );
    }

    #[test]
    fn touching_or_overlapping_boxes_are_one_hole() {
        let boxes = [
            rect(10.0, 10.0, 15.0, 15.0),
            rect(15.0, 12.0, 20.0, 14.0),
            rect(19.0, 13.0, 25.0, 30.0),
        ];
        assert_eq!(obstacle_topology(&ARENA, &boxes).holes, 1);
    }

    #[test]
    fn a_box_at_the_wall_makes_no_hole_nor_does_what_touches_it() {
        let boxes = [
            rect(0.0, 20.0, 5.0, 25.0),   // on the west wall
            rect(5.0, 21.0, 12.0, 23.0),  // touches it
            rect(60.0, 45.0, 70.0, 50.0), // on the north wall
            rect(30.0, 30.0, 32.0, 32.0), // free
        ];
        assert_eq!(
            obstacle_topology(&ARENA, &boxes),
            ObstacleTopology {
                obstacles: 4,
                wall_touching: 2,
                holes: 1
            }
        );
    }

    #[test]
    fn no_obstacles_no_holes() {
        assert_eq!(obstacle_topology(&ARENA, &[]), ObstacleTopology::default());
    }
}
