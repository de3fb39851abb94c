//! The ML-Agents GridSensor layout of the policy's observation: the paper
//! preset's, and the default (docs/design.md, section 5, "The GridSensor
//! layout").
//!
//! [`encode_gridsensor_into`] turns the same [`Scan`] that the `lcx` layout's
//! [`sensor::encode_into`] reads into the grid an ML-Agents 2.x
//! `GridSensor` (30 x 30 cells of 1 m, rotating with the agent, one-hot over
//! 4 tags) would produce. [`EncoderLayout`] names the two layouts and
//! dispatches between them, so the agent, the batched environment and the
//! launcher switch with one flag.
//!
//! Geometry, body frame (x forward, y left), output `obs_0[c, h, w]`:
//! - cell `(h, w)` is the closed box `x in [w - 15, w - 14]`,
//!   `y in [h - 15, h - 14]`, centre `(w - 14.5, h - 14.5)`: `w = 29` is the
//!   farthest ahead, `h = 29` the farthest left;
//! - the whole 30 x 30 m square, no range cut, no occlusion.
//!
//! Occupancy (an object is drawn in every cell its shape overlaps):
//! - a landmark is a disk of radius [`LANDMARK_RADIUS`]; it overlaps a cell
//!   when its centre is closer than the radius to the cell box (touching does
//!   not count: a landmark centred on a cell corner fills exactly 4 cells);
//! - an obstacle box, or another agent's 1 x 1 m square (rotated by its
//!   heading relative to this agent, `Scan::agent_headings`), overlaps a cell when their
//!   interiors meet (touching does not count);
//! - an outer wall (a [`ScanBox`] with `wall = true`) is drawn as its inner
//!   face only: the edge of its box nearest the agent, cut where it passes
//!   behind another wall's inner face (so a corner shows no stub outside the
//!   arena). A face has no area, so it fills every cell whose closed box it
//!   meets: a face lying exactly on a cell edge fills the cells on both sides;
//! - the agent itself is never in its scan, so it is never drawn.
//!
//! Shared cells: each object's distance for a cell is the distance from the
//! agent (the origin) to the point of the object's bounding box nearest the
//! cell centre; the smallest distance wins. Bounding boxes are taken in the
//! body frame: a landmark's is the 2 x 2 m square around it, another agent's
//! is the body-frame box around its (rotated) square, an obstacle is its own
//! box, a wall's is its inner face. Ties go to the object drawn first:
//! landmarks, then agents, then boxes, each in scan order (the same order
//! as the `lcx` layout).
//!
//! The cost is one pass over the cells each object covers plus one pass over
//! the 3,600 outputs; a distance is computed only for a cell that a second
//! object reaches. Nothing is allocated.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::sensor::{
    self, CH_AGENT, CH_DETECTED, CH_OBSTACLE, CH_UNDETECTED, GRID, OBS_LEN, SENSOR_RANGE, Scan,
    ScanBox, fceil, ffloor, quad_axis_aligned, quad_bounds, strip_extent,
};

/// Radius of a landmark's disk in the GridSensor layout, metres (the
/// authors' landmarks are spheres of radius 1 m).
pub const LANDMARK_RADIUS: f32 = 1.0;
/// Side of another agent's square in the GridSensor layout, metres.
pub const AGENT_SQUARE_SIDE: f32 = 1.0;
/// How far from the agent an object can be and still touch the 30 x 30 m
/// square, metres: the square's half-diagonal, 15 sqrt 2 = 21.21 m, plus the
/// largest reach of an object beyond its position, a landmark's radius of
/// 1 m (another agent's square reaches 0.71 m, and a box or a wall is
/// measured to its nearest point, so it reaches 0). The sim must send every
/// object within this distance when the GridSensor layout is on;
/// observations keep [`SENSOR_RANGE`] and line of sight.
pub const GRID_SCAN_RANGE: f32 = HALF * std::f32::consts::SQRT_2 + LANDMARK_RADIUS;

const HALF: f32 = GRID as f32 / 2.0; // 15.0
const CELLS: usize = GRID * GRID;
const EMPTY: u32 = u32::MAX;
const NO_TAG: u8 = u8::MAX;

/// Index of cell `(h, w)` in one channel plane (`h * 30 + w`).
#[inline]
pub fn gs_cell_index(h: usize, w: usize) -> usize {
    h * GRID + w
}

/// Body-frame centre of cell `(h, w)`: `(forward, left) = (w - 14.5, h - 14.5)`.
#[inline]
pub fn gs_cell_centre(h: usize, w: usize) -> (f32, f32) {
    (w as f32 - (HALF - 0.5), h as f32 - (HALF - 0.5))
}

/// Cells `i` (inclusive lo, exclusive hi) whose span `[i - 15, i - 14]`
/// overlaps the open interval `(lo, hi)`, clipped to the grid.
#[inline]
#[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN gives an empty span
fn open_span(lo: f32, hi: f32) -> (usize, usize) {
    // i - 14 > lo and i - 15 < hi
    let a = (ffloor(lo + (HALF - 1.0)) + 1.0).max(0.0);
    let b = fceil(hi + HALF).min(GRID as f32);
    if !(a < b) {
        return (0, 0);
    }
    (a as usize, b as usize)
}

/// Cells `i` whose closed span `[i - 15, i - 14]` meets the closed interval
/// `[lo, hi]`, clipped to the grid.
#[inline]
#[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN gives an empty span
fn closed_span(lo: f32, hi: f32) -> (usize, usize) {
    // i - 14 >= lo and i - 15 <= hi
    let a = fceil(lo + (HALF - 1.0)).max(0.0);
    let b = (ffloor(hi + HALF) + 1.0).min(GRID as f32);
    if !(a < b) {
        return (0, 0);
    }
    (a as usize, b as usize)
}

/// Calls `f` with every cell whose box meets the interior of the convex
/// quadrilateral `c` (counter-clockwise or clockwise) in an open set.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-safe comparisons
fn fill_convex(c: &[[f32; 2]; 4], mut f: impl FnMut(usize)) {
    let (x_lo, x_hi, y_lo, y_hi) = quad_bounds(c);
    let (w0, w1) = open_span(x_lo, x_hi);
    let (h0, h1) = open_span(y_lo, y_hi);
    if w0 >= w1 || h0 >= h1 {
        return;
    }
    let axis_aligned = quad_axis_aligned(c);
    for w in w0..w1 {
        let (hs, he) = if axis_aligned {
            (h0, h1)
        } else {
            // y-extent of the polygon clipped to the strip x in [bot, top]:
            // the polygon's interior meets a cell of the strip exactly when
            // the cell's y-interval meets the open extent (ya, yb)
            let bot = w as f32 - HALF;
            let top = bot + 1.0;
            let (ya, yb) = strip_extent(c, bot, top);
            if !(ya < yb) {
                continue;
            }
            let (hs, he) = open_span(ya, yb);
            (hs.max(h0), he.min(h1))
        };
        for h in hs..he {
            f(gs_cell_index(h, w));
        }
    }
}

/// Calls `f` with every cell whose closed box meets the segment `a`-`b`.
fn fill_segment(a: [f32; 2], b: [f32; 2], mut f: impl FnMut(usize)) {
    let (x_lo, x_hi) = (a[0].min(b[0]), a[0].max(b[0]));
    let (w0, w1) = closed_span(x_lo, x_hi);
    for w in w0..w1 {
        let (ya, yb) = if a[0] == b[0] {
            (a[1].min(b[1]), a[1].max(b[1]))
        } else {
            // the part of the segment over the strip x in [w - 15, w - 14]
            let s0 = (w as f32 - HALF).max(x_lo);
            let s1 = (w as f32 - HALF + 1.0).min(x_hi);
            let y_at = |x: f32| a[1] + (x - a[0]) / (b[0] - a[0]) * (b[1] - a[1]);
            let (u, v) = (y_at(s0), y_at(s1));
            (u.min(v), u.max(v))
        };
        let (hs, he) = closed_span(ya, yb);
        for h in hs..he {
            f(gs_cell_index(h, w));
        }
    }
}

#[inline]
fn dot(a: [f32; 2], b: [f32; 2]) -> f32 {
    a[0] * b[0] + a[1] * b[1]
}

/// Nearest point of the segment `a`-`b` to `q`.
#[inline]
fn nearest_on_segment(a: [f32; 2], b: [f32; 2], q: [f32; 2]) -> [f32; 2] {
    let e = [b[0] - a[0], b[1] - a[1]];
    let ee = dot(e, e);
    let t = if ee > 0.0 {
        (dot([q[0] - a[0], q[1] - a[1]], e) / ee).clamp(0.0, 1.0)
    } else {
        0.0
    };
    [a[0] + t * e[0], a[1] + t * e[1]]
}

/// Nearest point of the convex quadrilateral `c` (counter-clockwise) to `q`:
/// `q` itself when inside.
fn nearest_on_box(c: &[[f32; 2]; 4], q: [f32; 2]) -> [f32; 2] {
    let mut inside = true;
    let mut best = q;
    let mut best_d = f32::INFINITY;
    for k in 0..4 {
        let a = c[k];
        let b = c[(k + 1) % 4];
        let e = [b[0] - a[0], b[1] - a[1]];
        if e[0] * (q[1] - a[1]) - e[1] * (q[0] - a[0]) < 0.0 {
            inside = false;
        }
        let p = nearest_on_segment(a, b, q);
        let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
        if d < best_d {
            best_d = d;
            best = p;
        }
    }
    if inside { q } else { best }
}

/// The edge of box `b` nearest the agent, as `(a, b, n)`: its ends and a
/// normal pointing to the agent's side of its line.
fn nearest_edge(bx: &ScanBox) -> ([f32; 2], [f32; 2], [f32; 2]) {
    let c = &bx.corners;
    let mut best = (c[0], c[1]);
    let mut best_d = f32::INFINITY;
    for k in 0..4 {
        let (a, b) = (c[k], c[(k + 1) % 4]);
        let p = nearest_on_segment(a, b, [0.0, 0.0]);
        let d = dot(p, p);
        if d < best_d {
            best_d = d;
            best = (a, b);
        }
    }
    let (a, b) = best;
    let mut n = [b[1] - a[1], a[0] - b[0]];
    if dot(n, [-a[0], -a[1]]) < 0.0 {
        n = [-n[0], -n[1]];
    }
    (a, b, n)
}

/// The inner face of wall `i` of `scan.obstacles`: its edge nearest the
/// agent, cut to the agent's side of every other wall's inner face line.
/// `None` when nothing is left.
fn wall_face(scan: &Scan, i: usize) -> Option<([f32; 2], [f32; 2])> {
    let (mut a, mut b, _) = nearest_edge(&scan.obstacles[i]);
    for (j, other) in scan.obstacles.iter().enumerate() {
        if j == i || !other.wall || !finite_box(other) {
            continue;
        }
        let (o, _, n) = nearest_edge(other);
        let ga = dot(n, [a[0] - o[0], a[1] - o[1]]);
        let gb = dot(n, [b[0] - o[0], b[1] - o[1]]);
        if ga < 0.0 && gb < 0.0 {
            return None;
        }
        if ga < 0.0 || gb < 0.0 {
            let t = ga / (ga - gb);
            let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
            if ga < 0.0 {
                a = p;
            } else {
                b = p;
            }
        }
    }
    Some((a, b))
}

#[inline]
fn finite_box(b: &ScanBox) -> bool {
    b.corners
        .iter()
        .all(|p| p[0].is_finite() && p[1].is_finite())
}

/// Corners (counter-clockwise) of another agent's square at `(x, y)`,
/// rotated by `heading` (radians, counter-clockwise, relative to this agent).
fn agent_square(x: f32, y: f32, heading: f32) -> [[f32; 2]; 4] {
    let half = 0.5 * AGENT_SQUARE_SIDE;
    if heading == 0.0 {
        return [
            [x - half, y - half],
            [x + half, y - half],
            [x + half, y + half],
            [x - half, y + half],
        ];
    }
    let (s, c) = heading.sin_cos();
    let u = [half * c, half * s];
    let v = [-half * s, half * c];
    [
        [x - u[0] - v[0], y - u[1] - v[1]],
        [x + u[0] - v[0], y + u[1] - v[1]],
        [x + u[0] + v[0], y + u[1] + v[1]],
        [x - u[0] + v[0], y - u[1] + v[1]],
    ]
}

/// Half-extent of the body-frame bounding box of a square of side 1 m
/// rotated by `heading`.
#[inline]
fn agent_half_extent(heading: f32) -> f32 {
    if heading == 0.0 {
        return 0.5 * AGENT_SQUARE_SIDE;
    }
    let (s, c) = heading.sin_cos();
    0.5 * AGENT_SQUARE_SIDE * (c.abs() + s.abs())
}

/// Squared distance from the agent to the point of the box `[x - e, x + e]
/// x [y - e, y + e]` nearest `q`.
#[inline]
fn square_dist2(x: f32, y: f32, e: f32, q: [f32; 2]) -> f32 {
    let px = q[0].clamp(x - e, x + e);
    let py = q[1].clamp(y - e, y + e);
    px * px + py * py
}

/// What the tie-breaking distance needs to know about the scan.
struct Objects<'a> {
    scan: &'a Scan,
    headings: &'a [f32],
}

impl Objects<'_> {
    #[inline]
    fn heading(&self, k: usize) -> f32 {
        self.headings
            .get(k)
            .copied()
            .filter(|h| h.is_finite())
            .unwrap_or(0.0)
    }

    /// Squared distance from the agent to the point of object `obj`'s
    /// bounding box nearest `q` (object numbering: landmarks, agents, boxes).
    fn dist2(&self, obj: usize, q: [f32; 2]) -> f32 {
        let nl = self.scan.landmarks.len();
        let na = self.scan.agents.len();
        if obj < nl {
            let l = &self.scan.landmarks[obj];
            return square_dist2(l.x, l.y, LANDMARK_RADIUS, q);
        }
        if obj < nl + na {
            let k = obj - nl;
            let [x, y] = self.scan.agents[k];
            return square_dist2(x, y, agent_half_extent(self.heading(k)), q);
        }
        let i = obj - nl - na;
        let b = &self.scan.obstacles[i];
        let p = if b.wall {
            match wall_face(self.scan, i) {
                Some((a, e)) => nearest_on_segment(a, e, q),
                None => return f32::INFINITY,
            }
        } else {
            nearest_on_box(&b.corners, q)
        };
        dot(p, p)
    }
}

struct Canvas {
    owner: [u32; CELLS],
    dist: [f32; CELLS],
    tag: [u8; CELLS],
}

impl Canvas {
    #[inline]
    fn claim(&mut self, i: usize, obj: usize, ch: u8, objs: &Objects) {
        let cur = self.owner[i];
        if cur == EMPTY {
            self.owner[i] = obj as u32;
            self.tag[i] = ch;
            self.dist[i] = f32::NAN;
            return;
        }
        let (x, y) = gs_cell_centre(i / GRID, i % GRID);
        let q = [x, y];
        let mut dc = self.dist[i];
        if dc.is_nan() {
            dc = objs.dist2(cur as usize, q);
            self.dist[i] = dc;
        }
        let dn = objs.dist2(obj, q);
        if dn < dc {
            self.owner[i] = obj as u32;
            self.tag[i] = ch;
            self.dist[i] = dn;
        }
    }
}

/// Encode a scan in the GridSensor layout into `out` (length [`OBS_LEN`],
/// `obs_0[c, h, w]`), overwriting it; other agents are drawn as squares
/// turned by `scan.agent_headings` (aligned with this agent where a heading
/// is missing). `detected(id)`
/// says whether landmark `id` is in the agent's complex (channel 3) or not
/// (channel 0). Objects with a non-finite coordinate are ignored.
///
/// # Panics
/// If `out.len() != OBS_LEN`.
pub fn encode_gridsensor_into(scan: &Scan, detected: impl Fn(u32) -> bool, out: &mut [f32]) {
    encode_gridsensor_with_headings_into(scan, &scan.agent_headings, detected, out)
}

/// [`encode_gridsensor_into`] with the other agents' headings:
/// `headings[k]` is the heading of `scan.agents[k]` relative to this agent,
/// radians, counter-clockwise; a missing or non-finite entry counts as 0
/// (the square aligned with this agent).
///
/// # Panics
/// If `out.len() != OBS_LEN`.
pub fn encode_gridsensor_with_headings_into(
    scan: &Scan,
    headings: &[f32],
    detected: impl Fn(u32) -> bool,
    out: &mut [f32],
) {
    assert_eq!(
        out.len(),
        OBS_LEN,
        "encoder output must have {OBS_LEN} floats"
    );
    let objs = Objects { scan, headings };
    let mut cv = Canvas {
        owner: [EMPTY; CELLS],
        dist: [0.0; CELLS],
        tag: [NO_TAG; CELLS],
    };
    let r = LANDMARK_RADIUS;

    for (obj, l) in scan.landmarks.iter().enumerate() {
        let (x, y) = (l.x, l.y);
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        let (w0, w1) = open_span(x - r, x + r);
        let (h0, h1) = open_span(y - r, y + r);
        if w0 >= w1 || h0 >= h1 {
            continue;
        }
        let ch = if detected(l.id) {
            CH_DETECTED
        } else {
            CH_UNDETECTED
        } as u8;
        for w in w0..w1 {
            let bot = w as f32 - HALF; // the cell's x span is [bot, bot + 1]
            let dx = (bot - x).max(x - (bot + 1.0)).max(0.0);
            for h in h0..h1 {
                let lo = h as f32 - HALF;
                let dy = (lo - y).max(y - (lo + 1.0)).max(0.0);
                if dx * dx + dy * dy < r * r {
                    cv.claim(gs_cell_index(h, w), obj, ch, &objs);
                }
            }
        }
    }

    let nl = scan.landmarks.len();
    for (k, a) in scan.agents.iter().enumerate() {
        if !(a[0].is_finite() && a[1].is_finite()) {
            continue;
        }
        let square = agent_square(a[0], a[1], objs.heading(k));
        let obj = nl + k;
        fill_convex(&square, |i| cv.claim(i, obj, CH_AGENT as u8, &objs));
    }

    let base = nl + scan.agents.len();
    for (i, b) in scan.obstacles.iter().enumerate() {
        if !finite_box(b) {
            continue;
        }
        let obj = base + i;
        if b.wall {
            if let Some((a, e)) = wall_face(scan, i) {
                fill_segment(a, e, |c| cv.claim(c, obj, CH_OBSTACLE as u8, &objs));
            }
        } else {
            fill_convex(&b.corners, |c| cv.claim(c, obj, CH_OBSTACLE as u8, &objs));
        }
    }

    for (ch, plane) in out.chunks_exact_mut(CELLS).enumerate() {
        let ch = ch as u8;
        for (o, t) in plane.iter_mut().zip(cv.tag.iter()) {
            *o = if *t == ch { 1.0 } else { 0.0 };
        }
    }
}

/// [`encode_gridsensor_into`] into a fresh vector.
pub fn encode_gridsensor(scan: &Scan, detected: impl Fn(u32) -> bool) -> Vec<f32> {
    let mut out = vec![0.0; OBS_LEN];
    encode_gridsensor_into(scan, detected, &mut out);
    out
}

/// Which grid layout turns a scan into the policy's observation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EncoderLayout {
    /// The `lcx` layout ([`sensor::encode_into`]): row 0 ahead, column 0
    /// left, point landmarks, a 15 m disk.
    Lcx,
    /// ML-Agents' GridSensor ([`encode_gridsensor_into`]), the paper's.
    /// `Default` ([`crate::preset::WorldPreset::PAPER`]).
    #[default]
    GridSensor,
}

impl EncoderLayout {
    /// Both layouts.
    pub const ALL: [EncoderLayout; 2] = [EncoderLayout::Lcx, EncoderLayout::GridSensor];

    /// The name used on command lines and in files (`lcx`, `gridsensor`).
    pub fn name(self) -> &'static str {
        match self {
            EncoderLayout::Lcx => "lcx",
            EncoderLayout::GridSensor => "gridsensor",
        }
    }

    /// Encode `scan` into `out` in this layout (see [`sensor::encode_into`]
    /// and [`encode_gridsensor_into`]).
    ///
    /// # Panics
    /// If `out.len() != OBS_LEN`.
    pub fn encode_into(self, scan: &Scan, detected: impl Fn(u32) -> bool, out: &mut [f32]) {
        match self {
            EncoderLayout::Lcx => sensor::encode_into(scan, detected, out),
            EncoderLayout::GridSensor => encode_gridsensor_into(scan, detected, out),
        }
    }

    /// How far the scan must reach for this layout, metres:
    /// [`SENSOR_RANGE`] for `Lcx`, [`GRID_SCAN_RANGE`] for `GridSensor`.
    pub fn scan_range(self) -> f32 {
        match self {
            EncoderLayout::Lcx => SENSOR_RANGE,
            EncoderLayout::GridSensor => GRID_SCAN_RANGE,
        }
    }
}

impl fmt::Display for EncoderLayout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A layout name that is neither `lcx` nor `gridsensor`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown encoder layout {0:?} (expected lcx or gridsensor)")]
pub struct UnknownLayout(pub String);

impl FromStr for EncoderLayout {
    type Err = UnknownLayout;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        EncoderLayout::ALL
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| UnknownLayout(s.to_string()))
    }
}

// Exact-cell tests of every rule: proto/tests/grid_sensor.rs.
