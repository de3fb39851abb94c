//! Exact-cell tests of the GridSensor layout (docs/design.md, section 5,
//! "The GridSensor layout"). Every expected cell is derived by hand from the
//! rules, in the comments: cell (h, w) is the box x in [w - 15, w - 14]
//! (forward), y in [h - 15, h - 14] (left), centre (w - 14.5, h - 14.5).

use std::collections::BTreeSet;

use lcx_proto::grid_sensor::{
    EncoderLayout, GRID_SCAN_RANGE, encode_gridsensor, encode_gridsensor_into,
    encode_gridsensor_with_headings_into, gs_cell_index,
};
use lcx_proto::sensor::{
    CH_AGENT, CH_DETECTED, CH_OBSTACLE, CH_UNDETECTED, GRID, OBS_LEN, Scan, ScanBox, ScanLandmark,
    encode,
};

const CELLS: usize = GRID * GRID;

fn lm(id: u32, x: f32, y: f32) -> ScanLandmark {
    ScanLandmark {
        id,
        x,
        y,
        in_sight: true,
    }
}

fn aabb(x0: f32, y0: f32, x1: f32, y1: f32) -> ScanBox {
    ScanBox::from_world_aabb([x0, y0], [x1, y1], 1.0, 0.0)
}

/// The (h, w) cells set in channel `ch`.
fn cells(out: &[f32], ch: usize) -> BTreeSet<(usize, usize)> {
    (0..CELLS)
        .filter(|&i| out[ch * CELLS + i] != 0.0)
        .map(|i| (i / GRID, i % GRID))
        .collect()
}

fn set(v: &[(usize, usize)]) -> BTreeSet<(usize, usize)> {
    v.iter().copied().collect()
}

fn block(
    hs: std::ops::RangeInclusive<usize>,
    ws: std::ops::RangeInclusive<usize>,
) -> BTreeSet<(usize, usize)> {
    hs.flat_map(|h| ws.clone().map(move |w| (h, w))).collect()
}

fn only(out: &[f32], ch: usize, expected: &BTreeSet<(usize, usize)>) {
    for c in 0..4 {
        let got = cells(out, c);
        if c == ch {
            assert_eq!(&got, expected, "channel {c}");
        } else {
            assert!(got.is_empty(), "channel {c} should be empty: {got:?}");
        }
    }
}

fn channel_at(out: &[f32], h: usize, w: usize) -> Option<usize> {
    let set: Vec<usize> = (0..4)
        .filter(|c| out[c * CELLS + gs_cell_index(h, w)] != 0.0)
        .collect();
    assert!(set.len() <= 1, "cell ({h}, {w}) in channels {set:?}");
    set.first().copied()
}

#[test]
fn empty_scan_is_all_zero_and_the_agent_itself_is_not_drawn() {
    // The scan never holds the sensing agent, and nothing else draws it:
    // the four cells around the origin, (14..=15, 14..=15), stay empty.
    let out = encode_gridsensor(&Scan::default(), |_| true);
    assert_eq!(out.len(), OBS_LEN);
    assert!(out.iter().all(|v| *v == 0.0));
}

#[test]
fn landmark_10_m_straight_ahead_fills_the_four_cells_at_its_corner() {
    // Centre (10, 0) is the corner x = 10 (between w = 24, x in [9, 10], and
    // w = 25, [10, 11]), y = 0 (between h = 14, y in [-1, 0], and h = 15,
    // [0, 1]). Those 4 cells hold points within 1 m. The next cells out
    // (w = 23 or 26, h = 13 or 16) are exactly 1 m away: touching, not drawn.
    let scan = Scan {
        landmarks: vec![lm(1, 10.0, 0.0)],
        ..Default::default()
    };
    let out = encode_gridsensor(&scan, |_| false);
    only(&out, CH_UNDETECTED, &block(14..=15, 24..=25));
}

#[test]
fn landmark_5_m_to_the_left_is_in_rows_19_and_20() {
    // Centre (0, 5): x in (-1, 1) -> w = 14 ([-1, 0]) and 15 ([0, 1]);
    // y in (4, 6) -> h = 19 ([4, 5]) and 20 ([5, 6]). Detected: channel 3.
    let scan = Scan {
        landmarks: vec![lm(9, 0.0, 5.0)],
        ..Default::default()
    };
    let out = encode_gridsensor(&scan, |id| id == 9);
    only(&out, CH_DETECTED, &block(19..=20, 14..=15));
}

#[test]
fn landmark_at_a_cell_centre_fills_nine_cells() {
    // Centre (10.5, -4.5) is the centre of w = 25 (x in [10, 11]), h = 10
    // (y in [-5, -4]). Its 4 edge neighbours are 0.5 m away, its 4 corner
    // neighbours sqrt(0.5) = 0.71 m: all < 1. The next ring is >= 1.5 m away.
    let scan = Scan {
        landmarks: vec![lm(1, 10.5, -4.5)],
        ..Default::default()
    };
    let out = encode_gridsensor(&scan, |_| false);
    only(&out, CH_UNDETECTED, &block(9..=11, 24..=26));
}

#[test]
fn landmark_on_a_cell_corner_fills_exactly_four_cells_and_eight_when_nudged() {
    // Centre (-7, 3): x in (-8, -6) -> w = 7 ([-8, -7]) and 8 ([-7, -6]);
    // y in (2, 4) -> h = 17 ([2, 3]) and 18 ([3, 4]). An edge neighbour such
    // as w = 9 (x in [-6, -5]), h = 17 has its nearest point (-6, 3) at
    // exactly 1 m: touching, not drawn.
    let scan = Scan {
        landmarks: vec![lm(1, -7.0, 3.0)],
        ..Default::default()
    };
    let out = encode_gridsensor(&scan, |_| false);
    only(&out, CH_UNDETECTED, &block(17..=18, 7..=8));

    // Nudged by (+0.01, +0.01): the edge neighbours on the +x side (w = 9,
    // h = 17 and 18: nearest points (-6, 3) and (-6, 3.01), at 0.990 and
    // 0.99 m) and on the +y side (h = 19, w = 7 and 8: nearest points
    // (-7, 4) and (-6.99, 4), at 0.990 and 0.99 m) join; the -x and -y
    // sides are 1.01 m away, the diagonal cell (19, 9) 1.40 m.
    let scan = Scan {
        landmarks: vec![lm(1, -6.99, 3.01)],
        ..Default::default()
    };
    let out = encode_gridsensor(&scan, |_| false);
    let mut expected = block(17..=18, 7..=8);
    expected.extend([(17, 9), (18, 9), (19, 7), (19, 8)]);
    only(&out, CH_UNDETECTED, &expected);
}

#[test]
fn the_whole_square_is_covered_and_the_axes_point_ahead_and_left() {
    // (14, 14), 19.8 m away: the corner x = 14 (w = 28, [13, 14] and w = 29,
    // [14, 15]), y = 14 (h = 28 and 29): farthest ahead and left.
    // (-14, -14): w = 0 ([-15, -14]) and 1, h = 0 and 1: behind and right.
    let scan = Scan {
        landmarks: vec![lm(1, 14.0, 14.0), lm(2, -14.0, -14.0)],
        ..Default::default()
    };
    let out = encode_gridsensor(&scan, |id| id == 2);
    only_pair(&out, &block(28..=29, 28..=29), &block(0..=1, 0..=1));
    // the `lcx` layout cuts both (their cells' centres are > 15 m away)
    assert!(encode(&scan, |_| false).iter().all(|v| *v == 0.0));
}

fn only_pair(
    out: &[f32],
    undetected: &BTreeSet<(usize, usize)>,
    detected: &BTreeSet<(usize, usize)>,
) {
    assert_eq!(&cells(out, CH_UNDETECTED), undetected);
    assert_eq!(&cells(out, CH_DETECTED), detected);
    assert!(cells(out, CH_AGENT).is_empty());
    assert!(cells(out, CH_OBSTACLE).is_empty());
}

#[test]
fn nothing_beyond_grid_scan_range_can_touch_the_square() {
    // On the diagonal at distance r, the landmark is at (r, r) / sqrt 2; the
    // corner cell (29, 29) is [14, 15]^2, its nearest point (15, 15), at
    // sqrt 2 (r / sqrt 2 - 15) = r - 21.21 m. r = 22.2 gives 0.99 m < 1:
    // drawn; r = 22.3 gives 1.09 m: not. GRID_SCAN_RANGE = 21.21 + 1.
    assert!((GRID_SCAN_RANGE - 22.2132).abs() < 1e-3);
    let at = |r: f32| {
        let s = r / std::f32::consts::SQRT_2;
        Scan {
            landmarks: vec![lm(1, s, s)],
            ..Default::default()
        }
    };
    let out = encode_gridsensor(&at(22.2), |_| false);
    only(&out, CH_UNDETECTED, &set(&[(29, 29)]));
    let out = encode_gridsensor(&at(22.3), |_| false);
    assert!(out.iter().all(|v| *v == 0.0));
}

#[test]
fn a_wall_face_at_12_m_is_a_line_of_cells_and_its_box_is_not_drawn() {
    // Wall box x in [12, 22] ahead. Its inner face is the line x = 12, which
    // is the edge between w = 26 (x in [11, 12]) and w = 27 ([12, 13]); a
    // face fills every cell whose closed box it meets: both columns, every h
    // (the face spans y in [-300, 300]). The box behind the face (w = 28,
    // 29) is empty.
    let wall = |x: f32| Scan {
        obstacles: vec![aabb(x, -300.0, x + 10.0, 300.0).with_wall(true)],
        ..Default::default()
    };
    let out = encode_gridsensor(&wall(12.0), |_| false);
    only(&out, CH_OBSTACLE, &block(0..=29, 26..=27));
    // At 12.4 m the face lies inside w = 27 ([12, 13]) only.
    let out = encode_gridsensor(&wall(12.4), |_| false);
    only(&out, CH_OBSTACLE, &block(0..=29, 27..=27));
    // The same box as an obstacle fills its interior x in (12, 22): w = 27
    // ([12, 13]) to 29 (clipped by the grid).
    let mut scan = wall(12.0);
    scan.obstacles[0].wall = false;
    let out = encode_gridsensor(&scan, |_| false);
    only(&out, CH_OBSTACLE, &block(0..=29, 27..=29));
}

#[test]
fn a_wall_corner_draws_no_stub_outside_the_arena() {
    // The sim's walls near an arena corner ahead-left: the front wall spans
    // y in [-310, 16.6] (it runs 10 m past the corner, along the left wall's
    // end), face x = 12.4; the left wall spans x in [-300, 12.4], face
    // y = 6.6. The front face is cut to the agent's side of the left face,
    // y <= 6.6: column w = 27 (x in [12, 13]), rows with h - 15 <= 6.6, so
    // h <= 21. The left face y = 6.6 is in row h = 21 (y in [6, 7]), columns
    // with w - 15 <= 12.4, so w <= 27. Uncut, the front face would add
    // (22..=29, 27) outside the arena.
    let scan = Scan {
        obstacles: vec![
            aabb(12.4, -310.0, 22.4, 16.6).with_wall(true),
            aabb(-300.0, 6.6, 12.4, 16.6).with_wall(true),
        ],
        ..Default::default()
    };
    let out = encode_gridsensor(&scan, |_| false);
    let mut expected = block(0..=21, 27..=27);
    expected.extend(block(21..=21, 0..=27));
    assert_eq!(expected.len(), 22 + 28 - 1);
    only(&out, CH_OBSTACLE, &expected);
}

#[test]
fn another_agent_is_a_square_rotated_with_it() {
    // Agent centre (5.5, 3.5), the centre of w = 20 (x in [5, 6]), h = 18
    // (y in [3, 4]).
    let scan = Scan {
        agents: vec![[5.5, 3.5]],
        ..Default::default()
    };
    let mut out = vec![0.0; OBS_LEN];
    // Aligned with this agent (heading 0, and what the scan alone gives):
    // the square is exactly that cell; its neighbours only touch it.
    encode_gridsensor_into(&scan, |_| false, &mut out);
    only(&out, CH_AGENT, &set(&[(18, 20)]));
    encode_gridsensor_with_headings_into(&scan, &[0.0], |_| false, &mut out);
    only(&out, CH_AGENT, &set(&[(18, 20)]));
    // Turned 45 degrees: a diamond |dx| + |dy| < sqrt(0.5) = 0.707 around
    // the centre; its corners reach 0.207 m into the 4 edge neighbours; a
    // diagonal neighbour's nearest corner has |dx| + |dy| = 1: outside.
    encode_gridsensor_with_headings_into(
        &scan,
        &[std::f32::consts::FRAC_PI_4],
        |_| false,
        &mut out,
    );
    only(
        &out,
        CH_AGENT,
        &set(&[(18, 20), (18, 19), (18, 21), (17, 20), (19, 20)]),
    );
}

#[test]
fn a_shared_cell_goes_to_the_nearest_bounding_box_point_not_the_nearest_centre() {
    // A (4.2, 0.5) undetected, B (6.0, 0.5) detected; row h = 15 (y in
    // [0, 1]):
    // - w = 19 (x in [4, 5]): A inside; B 1 m away (touching): A.
    // - w = 20 (x in [5, 6]), centre q = (5.5, 0.5): A 0.8 m away, B on its
    //   edge; both draw. A's box [3.2, 5.2] x [-0.5, 1.5] is nearest q at
    //   (5.2, 0.5), |.|^2 = 27.04 + 0.25 = 27.29; B's box [5, 7] x [-0.5,
    //   1.5] holds q, |q|^2 = 30.25 + 0.25 = 30.5. A wins.
    // - w = 21 (x in [6, 7]): B inside; A 1.8 m away: B.
    for order in [[0usize, 1], [1, 0]] {
        let both = [lm(1, 4.2, 0.5), lm(2, 6.0, 0.5)];
        let scan = Scan {
            landmarks: order.iter().map(|&k| both[k]).collect(),
            ..Default::default()
        };
        let out = encode_gridsensor(&scan, |id| id == 2);
        assert_eq!(channel_at(&out, 15, 19), Some(CH_UNDETECTED));
        assert_eq!(channel_at(&out, 15, 20), Some(CH_UNDETECTED), "{order:?}");
        assert_eq!(channel_at(&out, 15, 21), Some(CH_DETECTED));
    }
}

#[test]
fn ties_go_to_the_object_drawn_first() {
    // Landmark (7.5, 0.5) and obstacle x in [8, 12], y in [-2, 2] share
    // column w = 23 (x in [8, 9]) in rows h = 14, 15, 16 (the disk is 0.5,
    // 0.5 and 0.71 m from those cells). Their centres (8.5, -0.5), (8.5, 0.5),
    // (8.5, 1.5) lie in both bounding boxes (landmark [6.5, 8.5] x [-0.5,
    // 1.5], obstacle itself), so both distances are |q|: a tie, and
    // landmarks are drawn before boxes.
    let scan = Scan {
        landmarks: vec![lm(1, 7.5, 0.5)],
        obstacles: vec![aabb(8.0, -2.0, 12.0, 2.0)],
        ..Default::default()
    };
    let out = encode_gridsensor(&scan, |_| false);
    for h in 14..=16 {
        assert_eq!(channel_at(&out, h, 23), Some(CH_UNDETECTED), "h = {h}");
    }
    // the obstacle's own cells: x in (8, 12) -> w = 23..=26, y in (-2, 2)
    // -> h = 13..=16; the landmark's: w = 21..=23, h = 14..=16 (corners of
    // its 3 x 3 block at 0.71 m)
    assert_eq!(channel_at(&out, 13, 23), Some(CH_OBSTACLE));
    assert_eq!(channel_at(&out, 15, 24), Some(CH_OBSTACLE));
    assert_eq!(cells(&out, CH_OBSTACLE).len(), 16 - 3);
    assert_eq!(cells(&out, CH_UNDETECTED), block(14..=16, 21..=23));

    // Two landmarks 0.6 m apart, (2.0, 0.5) undetected and (2.6, 0.5)
    // detected, share w = 17 (x in [2, 3]), h = 15: its centre (2.5, 0.5) is
    // in both boxes ([1, 3] and [1.6, 3.6] in x): a tie, scan order decides.
    let a = lm(1, 2.0, 0.5);
    let b = lm(2, 2.6, 0.5);
    for (landmarks, ch) in [(vec![a, b], CH_UNDETECTED), (vec![b, a], CH_DETECTED)] {
        let scan = Scan {
            landmarks,
            ..Default::default()
        };
        let out = encode_gridsensor(&scan, |id| id == 2);
        assert_eq!(channel_at(&out, 15, 17), Some(ch));
    }
}

fn busy_scan() -> Scan {
    let mut landmarks = Vec::new();
    for k in 0..40u32 {
        let a = k as f32 * 0.61;
        let r = 2.0 + (k % 11) as f32 * 1.9;
        landmarks.push(lm(k, r * a.cos(), r * a.sin()));
    }
    landmarks.push(lm(99, f32::NAN, 1.0));
    Scan {
        landmarks,
        agents: vec![[6.0, -4.0], [-3.3, 8.7], [0.2, -0.4]],
        agent_headings: vec![],
        obstacles: vec![
            ScanBox::from_world_aabb([4.0, 3.0], [30.0, 20.0], 0.8, 0.6),
            ScanBox::from_world_aabb([-20.0, -16.0], [20.0, -12.0], 1.0, 0.0),
            ScanBox::from_world_aabb([-40.0, -30.0], [40.0, -20.0], 0.8, 0.6).with_wall(true),
            ScanBox::from_world_aabb([-19.0, -30.0], [-9.0, 30.0], 0.8, 0.6).with_wall(true),
        ],
    }
}

#[test]
fn the_grid_is_one_hot_and_overwrites_its_buffer() {
    let scan = busy_scan();
    let detected = |id: u32| id.is_multiple_of(3);
    let clean = encode_gridsensor(&scan, detected);
    for i in 0..CELLS {
        let s: f32 = (0..4).map(|c| clean[c * CELLS + i]).sum();
        assert!(s == 0.0 || s == 1.0, "cell {i} sums to {s}");
    }
    assert!(clean.iter().all(|v| *v == 0.0 || *v == 1.0));
    for ch in 0..4 {
        assert!(
            !cells(&clean, ch).is_empty(),
            "channel {ch} unused by the busy scan"
        );
    }
    let mut dirty = vec![7.0; OBS_LEN];
    encode_gridsensor_into(&scan, detected, &mut dirty);
    assert_eq!(dirty, clean);
}

#[test]
fn layouts_parse_display_and_dispatch() {
    assert_eq!(EncoderLayout::default(), EncoderLayout::GridSensor);
    for l in EncoderLayout::ALL {
        assert_eq!(l.to_string().parse::<EncoderLayout>(), Ok(l));
        let json = serde_json::to_string(&l).unwrap();
        assert_eq!(json, format!("\"{l}\""));
        assert_eq!(serde_json::from_str::<EncoderLayout>(&json).unwrap(), l);
    }
    assert_eq!("gridsensor".parse(), Ok(EncoderLayout::GridSensor));
    assert_eq!("lcx".parse(), Ok(EncoderLayout::Lcx));
    let err = "GridSensor".parse::<EncoderLayout>().unwrap_err();
    assert!(err.to_string().contains("lcx or gridsensor"), "{err}");
    assert_eq!(EncoderLayout::Lcx.scan_range(), 15.0);
    assert_eq!(EncoderLayout::GridSensor.scan_range(), GRID_SCAN_RANGE);

    let scan = busy_scan();
    let detected = |id: u32| id.is_multiple_of(2);
    let mut out = vec![0.0; OBS_LEN];
    EncoderLayout::Lcx.encode_into(&scan, detected, &mut out);
    assert_eq!(out, encode(&scan, detected));
    EncoderLayout::GridSensor.encode_into(&scan, detected, &mut out);
    assert_eq!(out, encode_gridsensor(&scan, detected));
    assert_ne!(encode(&scan, detected), encode_gridsensor(&scan, detected));
}

#[test]
fn the_wall_flag_is_optional_on_the_wire() {
    // an obstacle that is not a wall carries no `wall` field at all
    let b = aabb(1.0, 2.0, 3.0, 4.0);
    let json = serde_json::to_string(&b).unwrap();
    assert!(!json.contains("wall"), "{json}");
    assert_eq!(serde_json::from_str::<ScanBox>(&json).unwrap(), b);
    let w = b.with_wall(true);
    let json = serde_json::to_string(&w).unwrap();
    assert!(json.contains("\"wall\":true"), "{json}");
    assert_eq!(serde_json::from_str::<ScanBox>(&json).unwrap(), w);
    // the `lcx` layout draws a wall box like an obstacle
    let scan = |b: ScanBox| Scan {
        obstacles: vec![b],
        ..Default::default()
    };
    assert_eq!(encode(&scan(b), |_| false), encode(&scan(w), |_| false));
}
