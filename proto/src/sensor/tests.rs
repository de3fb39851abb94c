//! The sensor's and the lcx encoder's unit tests.

use super::*;
use std::collections::HashSet;

fn at(out: &[f32], ch: usize, row: usize, col: usize) -> f32 {
    out[ch * CELLS + row * GRID + col]
}

fn lm(id: u32, x: f32, y: f32) -> ScanLandmark {
    ScanLandmark {
        id,
        x,
        y,
        in_sight: true,
    }
}

#[test]
fn an_observation_keeps_the_nearest_landmarks_in_sight_up_to_the_cap() {
    let mut scan = Scan::default();
    // 40 in sight on a line ahead (id 100 + k at k + 1 m), one blocked at 0.5 m
    for k in 0..40u32 {
        scan.landmarks.push(lm(100 + k, 1.0 + k as f32 * 0.3, 0.0));
    }
    scan.landmarks.push(ScanLandmark {
        in_sight: false,
        ..lm(7, 0.5, 0.0)
    });
    let ids = scan.visible_ids();
    assert_eq!(ids.len(), MAX_OBSERVATION_LANDMARKS);
    let expected: Vec<u32> = (100..100 + MAX_OBSERVATION_LANDMARKS as u32).collect();
    assert_eq!(ids, expected);
    // below the cap: every landmark in sight, in scan order
    scan.landmarks.truncate(5);
    assert_eq!(scan.visible_ids(), vec![100, 101, 102, 103, 104]);
}

fn aabb(x0: f32, y0: f32, x1: f32, y1: f32) -> ScanBox {
    ScanBox::from_world_aabb([x0, y0], [x1, y1], 1.0, 0.0)
}

fn count(out: &[f32], ch: usize) -> usize {
    out[ch * CELLS..(ch + 1) * CELLS]
        .iter()
        .filter(|v| **v != 0.0)
        .count()
}

#[test]
fn empty_scan_is_all_zero() {
    let out = encode(&Scan::default(), |_| false);
    assert_eq!(out.len(), OBS_LEN);
    assert!(out.iter().all(|v| *v == 0.0));
}

#[test]
fn landmark_straight_ahead_is_centre_column_near_row_0() {
    let scan = Scan {
        landmarks: vec![lm(7, 13.7, 0.3)],
        ..Default::default()
    };
    let out = encode(&scan, |_| false);
    // x = 13.7 -> row floor(15 - 13.7) = 1; y = 0.3 -> col floor(14.7) = 14
    assert_eq!(at(&out, CH_UNDETECTED, 1, 14), 1.0);
    assert_eq!(out.iter().filter(|v| **v != 0.0).count(), 1);
    // just right of the axis -> col 15
    let scan = Scan {
        landmarks: vec![lm(7, 13.7, -0.3)],
        ..Default::default()
    };
    let out = encode(&scan, |_| false);
    assert_eq!(at(&out, CH_UNDETECTED, 1, 15), 1.0);
}

#[test]
fn landmark_to_the_left_is_a_low_column() {
    let scan = Scan {
        landmarks: vec![lm(3, 0.5, 12.2)],
        ..Default::default()
    };
    let out = encode(&scan, |_| false);
    // row floor(14.5) = 14, col floor(2.8) = 2
    assert_eq!(at(&out, CH_UNDETECTED, 14, 2), 1.0);
    assert_eq!(count(&out, CH_UNDETECTED), 1);
}

#[test]
fn detected_landmarks_go_to_channel_3() {
    let scan = Scan {
        landmarks: vec![lm(1, 5.5, 0.5), lm(2, -5.5, -0.5)],
        ..Default::default()
    };
    let det: HashSet<u32> = [2].into_iter().collect();
    let out = encode(&scan, |id| det.contains(&id));
    assert_eq!(at(&out, CH_UNDETECTED, 9, 14), 1.0);
    assert_eq!(at(&out, CH_DETECTED, 20, 15), 1.0);
    assert_eq!(count(&out, CH_UNDETECTED), 1);
    assert_eq!(count(&out, CH_DETECTED), 1);
}

#[test]
fn cells_beyond_range_are_zero() {
    // Landmark at 14.9 m along the diagonal: inside range, but its cell
    // centre (row 4, col 4: 10.5, 10.5 -> 14.85 m) ... check exact corner.
    // (14.9, 0.5): cell row 0, col 14, centre (14.5, 0.5) at 14.509 m: in range.
    let scan = Scan {
        landmarks: vec![lm(1, 14.9, 0.5)],
        ..Default::default()
    };
    assert_eq!(at(&encode(&scan, |_| false), CH_UNDETECTED, 0, 14), 1.0);
    // (10.8, 10.8) is 15.27 m: cell row 4, col 4, centre (10.5,10.5) = 14.85 m: shown.
    // (11.2, 10.2): row 3, col 4, centre (11.5, 10.5) = 15.57 m: zero.
    let scan = Scan {
        landmarks: vec![lm(1, 11.2, 10.2)],
        ..Default::default()
    };
    assert!(encode(&scan, |_| false).iter().all(|v| *v == 0.0));
    // A box covering the whole grid: only in-range cells are set.
    let scan = Scan {
        obstacles: vec![aabb(-20.0, -20.0, 20.0, 20.0)],
        ..Default::default()
    };
    let out = encode(&scan, |_| false);
    let mut expect = 0;
    for r in 0..GRID {
        for c in 0..GRID {
            let inr = cell_in_range(r, c);
            expect += inr as usize;
            assert_eq!(
                at(&out, CH_OBSTACLE, r, c),
                if inr { 1.0 } else { 0.0 },
                "cell {r},{c}"
            );
        }
    }
    assert_eq!(count(&out, CH_OBSTACLE), expect);
    assert!(at(&out, CH_OBSTACLE, 0, 0) == 0.0 && at(&out, CH_OBSTACLE, 29, 29) == 0.0);
    assert_eq!(at(&out, CH_OBSTACLE, 0, 14), 1.0);
}

#[test]
fn obstacle_edge_on_the_right_fills_right_cells() {
    // Wall to the right: y in [-20, -10], x in [-3, 3].
    let scan = Scan {
        obstacles: vec![aabb(-3.0, -20.0, 3.0, -10.0)],
        ..Default::default()
    };
    let out = encode(&scan, |_| false);
    for r in 0..GRID {
        for c in 0..GRID {
            // rows overlapping x in (-3, 3): rows 12..=17; cols with y < -10: cols 25..=29
            let want = (12..=17).contains(&r) && c >= 25 && cell_in_range(r, c);
            assert_eq!(at(&out, CH_OBSTACLE, r, c) == 1.0, want, "cell {r},{c}");
        }
    }
    // col 25 spans y in [-11, -10]; col 24 spans [-10, -9]: touching, not filled
    assert_eq!(at(&out, CH_OBSTACLE, 14, 25), 1.0);
    assert_eq!(at(&out, CH_OBSTACLE, 14, 24), 0.0);
    assert_eq!(at(&out, CH_OBSTACLE, 14, 29), 1.0);
    // cell (12, 29): centre (2.5, -14.5) -> 14.71 m, in range
    assert_eq!(at(&out, CH_OBSTACLE, 12, 29), 1.0);
}

#[test]
fn rotated_box_uses_separating_axes() {
    // A thin box rotated 45 degrees: a diagonal strip through (5, 5).
    let s = std::f32::consts::FRAC_1_SQRT_2;
    // world box around (0,0) rotated: build corners directly, CCW.
    let h = [3.0f32, 0.2f32]; // half-length along (s, s), half-width along (-s, s)
    let u = [s, s];
    let v = [-s, s];
    let c = [5.0f32, 5.0f32];
    let corner = |a: f32, b: f32| {
        [
            c[0] + a * h[0] * u[0] + b * h[1] * v[0],
            c[1] + a * h[0] * u[1] + b * h[1] * v[1],
        ]
    };
    let bx = ScanBox {
        corners: [
            corner(-1.0, -1.0),
            corner(1.0, -1.0),
            corner(1.0, 1.0),
            corner(-1.0, 1.0),
        ],
        wall: false,
    };
    let out = encode(
        &Scan {
            obstacles: vec![bx],
            ..Default::default()
        },
        |_| false,
    );
    // The strip passes through cell containing (5.2, 5.2) (row 9, col 9) and
    // (3.2, 3.2) (row 11, col 11); the far-off-diagonal cells (row 9, col 11:
    // x in [5,6], y in [3,4]) are at distance >= 1.4 from the axis line: empty.
    assert_eq!(at(&out, CH_OBSTACLE, 9, 9), 1.0);
    assert_eq!(at(&out, CH_OBSTACLE, 11, 11), 1.0);
    assert_eq!(at(&out, CH_OBSTACLE, 9, 11), 0.0);
    assert_eq!(at(&out, CH_OBSTACLE, 11, 9), 0.0);
    // the bounding box is 5x5 cells but the strip covers far fewer
    let n = count(&out, CH_OBSTACLE);
    assert!(n > 5 && n < 20, "{n}");
}

#[test]
fn agents_are_disks() {
    // Agent centred on a cell corner (5, 0): the 4 cells around the corner,
    // plus the neighbours whose square comes within 1 m: a disk of radius 1
    // centred on a grid vertex overlaps exactly the 4 cells sharing it
    // (other cells are >= 1 m away, touching only).
    let scan = Scan {
        agents: vec![[5.0, 0.0]],
        ..Default::default()
    };
    let out = encode(&scan, |_| false);
    assert_eq!(count(&out, CH_AGENT), 4);
    for (r, c) in [(9, 14), (9, 15), (10, 14), (10, 15)] {
        assert_eq!(at(&out, CH_AGENT, r, c), 1.0);
    }
    // Centred in a cell: the cell and its 4 edge neighbours, plus the 4
    // diagonal neighbours (corner distance 0.707 < 1): 9 cells.
    let scan = Scan {
        agents: vec![[5.5, 0.5]],
        ..Default::default()
    };
    assert_eq!(count(&encode(&scan, |_| false), CH_AGENT), 9);
}

#[test]
fn closest_object_wins_a_cell() {
    // A landmark at (5.5, 0.5) and an agent disk whose centre is at (6.2, 0.5)
    // share cell (9, 14). Agent distance 6.2 - 1 = 5.2 < 5.52: agent wins.
    let scan = Scan {
        landmarks: vec![lm(1, 5.5, 0.5)],
        agents: vec![[6.2, 0.5]],
        ..Default::default()
    };
    let out = encode(&scan, |_| false);
    assert_eq!(at(&out, CH_AGENT, 9, 14), 1.0);
    assert_eq!(at(&out, CH_UNDETECTED, 9, 14), 0.0);
    // Landmark nearer than the box that shares its cell: landmark wins.
    // Box x in [5.6, 20] (nearest point 5.6 m) overlaps row 9 (x in [5, 6]).
    let scan = Scan {
        landmarks: vec![lm(1, 5.5, 0.5)],
        obstacles: vec![aabb(5.6, -1.0, 20.0, 1.0)],
        ..Default::default()
    };
    let out = encode(&scan, |_| false);
    assert_eq!(at(&out, CH_UNDETECTED, 9, 14), 1.0);
    assert_eq!(at(&out, CH_OBSTACLE, 9, 14), 0.0);
    assert_eq!(at(&out, CH_OBSTACLE, 9, 15), 1.0);
    // Box nearer: box x in [5.2, 20] (5.2 m) vs landmark at 5.52 m.
    let scan = Scan {
        landmarks: vec![lm(1, 5.5, 0.5)],
        obstacles: vec![aabb(5.2, -1.0, 20.0, 1.0)],
        ..Default::default()
    };
    let out = encode(&scan, |_| false);
    assert_eq!(at(&out, CH_UNDETECTED, 9, 14), 0.0);
    assert_eq!(at(&out, CH_OBSTACLE, 9, 14), 1.0);
    // Exactly one channel set per cell, always.
    for i in 0..CELLS {
        let s: f32 = (0..CHANNELS).map(|ch| out[ch * CELLS + i]).sum();
        assert!(s == 0.0 || s == 1.0);
    }
}

#[test]
fn box_rotation_with_heading() {
    // World box x in [5, 7], y in [-1, 1] relative to the agent; agent
    // heading +90 degrees (facing +y): the box is now to the agent's right.
    let b = ScanBox::from_world_aabb([5.0, -1.0], [7.0, 1.0], 0.0, 1.0);
    // body: x' = y, y' = -x  -> x' in [-1, 1], y' in [-7, -5]
    let out = encode(
        &Scan {
            obstacles: vec![b],
            ..Default::default()
        },
        |_| false,
    );
    // rows 14, 15 (x in (-1, 1)); cols with y in (-7,-5): cols 20, 21
    assert_eq!(count(&out, CH_OBSTACLE), 4);
    for (r, c) in [(14, 20), (14, 21), (15, 20), (15, 21)] {
        assert_eq!(at(&out, CH_OBSTACLE, r, c), 1.0);
    }
    assert!((b.distance_to_origin() - 5.0).abs() < 1e-6);
}

/// Reference: separating-axis test of every cell square against the box.
fn sat_cells(b: &ScanBox) -> Vec<bool> {
    let c = &b.corners;
    let mut axes = vec![[1.0f32, 0.0], [0.0, 1.0]];
    for k in 0..2 {
        let e = [c[k + 1][0] - c[k][0], c[k + 1][1] - c[k][1]];
        axes.push([-e[1], e[0]]);
    }
    let mut out = vec![false; CELLS];
    for row in 0..GRID {
        for col in 0..GRID {
            let top = HALF - row as f32;
            let left = HALF - col as f32;
            let sq = [
                [top, left],
                [top - 1.0, left],
                [top - 1.0, left - 1.0],
                [top, left - 1.0],
            ];
            let overlap = axes.iter().all(|n| {
                let pr = |pts: &[[f32; 2]]| {
                    pts.iter()
                        .map(|p| n[0] * p[0] + n[1] * p[1])
                        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| {
                            (lo.min(v), hi.max(v))
                        })
                };
                let (a0, a1) = pr(&sq);
                let (b0, b1) = pr(c);
                a1 > b0 && b1 > a0
            });
            out[row * GRID + col] = overlap && cell_in_range(row, col);
        }
    }
    out
}

#[test]
fn rotated_boxes_match_separating_axis_reference() {
    let mut z = 0x9e3779b97f4a7c15u64;
    let mut rnd = move || {
        z ^= z << 13;
        z ^= z >> 7;
        z ^= z << 17;
        (z >> 11) as f32 / (1u64 << 53) as f32
    };
    for _ in 0..3000 {
        let theta = rnd() * std::f32::consts::TAU;
        let (s, c) = theta.sin_cos();
        let x0 = rnd() * 50.0 - 25.0;
        let y0 = rnd() * 50.0 - 25.0;
        let w = 0.2 + rnd() * 30.0;
        let h = 0.2 + rnd() * 30.0;
        let b = ScanBox::from_world_aabb([x0, y0], [x0 + w, y0 + h], c, s);
        let out = encode(
            &Scan {
                obstacles: vec![b],
                ..Default::default()
            },
            |_| false,
        );
        let want = sat_cells(&b);
        for i in 0..CELLS {
            assert_eq!(
                out[CH_OBSTACLE * CELLS + i] == 1.0,
                want[i],
                "box {b:?} cell {i}"
            );
        }
    }
}

#[test]
fn fast_floor() {
    for v in [
        -3.5f32, -3.0, -0.2, -0.0, 0.0, 0.2, 1.0, 2.999, 14.5, 1e8, -1e8,
    ] {
        assert_eq!(ffloor(v), v.floor(), "{v}");
        assert_eq!(fceil(v), v.ceil(), "{v}");
    }
    assert!(ffloor(f32::NAN).is_nan());
    assert_eq!(ffloor(f32::INFINITY), f32::INFINITY);
    // a NaN landmark is ignored, not put in row 0
    let mut bad = aabb(1.0, 1.0, 3.0, 3.0);
    bad.corners[2][0] = f32::NAN;
    let scan = Scan {
        landmarks: vec![lm(1, f32::NAN, 0.0)],
        agents: vec![[f32::NAN, 1.0]],
        agent_headings: vec![],
        obstacles: vec![bad],
    };
    assert!(encode(&scan, |_| false).iter().all(|v| *v == 0.0));
}

#[test]
fn box_distance() {
    assert_eq!(aabb(-1.0, -1.0, 1.0, 1.0).distance_to_origin(), 0.0);
    assert!((aabb(3.0, 4.0, 5.0, 6.0).distance_to_origin() - 5.0).abs() < 1e-6);
    assert!((aabb(-2.0, 3.0, 2.0, 6.0).distance_to_origin() - 3.0).abs() < 1e-6);
}

#[test]
fn scan_roundtrips_through_json() {
    let scan = Scan {
        landmarks: vec![ScanLandmark {
            id: 4,
            x: 1.2345678,
            y: -9.87654,
            in_sight: false,
        }],
        agents: vec![[0.1, 0.2]],
        agent_headings: vec![],
        obstacles: vec![aabb(1.0, 2.0, 3.0, 4.0)],
    };
    let s = serde_json::to_string(&scan).unwrap();
    let back: Scan = serde_json::from_str(&s).unwrap();
    assert_eq!(scan, back);
    assert!(
        serde_json::from_str::<Scan>(r#"{"landmarks":[],"agents":[],"obstacles":[],"x":1}"#)
            .is_err()
    );
}
