//! Sensor scan and the shared encoder (see docs/design.md#5-sensor-encoding).
//!
//! A [`Scan`] is what a robot's omni-directional proximity sensor of range
//! [`SENSOR_RANGE`] returns, expressed in the robot's **body frame**:
//! `x` points forward, `y` points left (counter-clockwise positive). It never
//! carries the robot's global pose.
//!
//! [`encode_into`] turns a scan plus the agent's set of detected landmark ids
//! into the policy observation: a one-hot grid, CHW `[4, 30, 30]`, `f32`.
//!
//! Grid geometry (1 m cells, centred on the agent, rotating with it):
//! - row 0 is the farthest ahead: the centre of cell `(row, col)` is at
//!   `x = 14.5 - row`, `y = 14.5 - col`; so column 0 is the leftmost, and the
//!   cell spans `x in [14 - row, 15 - row]`, `y in [14 - col, 15 - col]`.
//! - cells whose centre is farther than [`SENSOR_RANGE`] from the agent are
//!   all zero.
//! - channels, in order: [`CH_UNDETECTED`] (landmark not in the agent's
//!   complex), [`CH_AGENT`], [`CH_OBSTACLE`] (obstacles and walls),
//!   [`CH_DETECTED`] (landmark in the agent's complex).
//!
//! Occupancy:
//! - a landmark is a point: it occupies the one cell containing it (a point
//!   on a cell boundary goes to the cell `floor(15 - x)`, `floor(15 - y)`);
//! - an agent is a disk of radius [`AGENT_RADIUS`]: it occupies every cell
//!   whose square overlaps the open disk (touching does not count);
//! - a box occupies every cell whose square overlaps the box's interior
//!   (separating-axis test; touching does not count).
//!
//! Closest object wins: each object has one distance to the agent, the
//! distance from the agent's centre (the body-frame origin) to the object's
//! nearest point: `|p|` for a landmark, `max(0, |c| - 1)` for an agent disk,
//! the Euclidean distance to the nearest point of the box (0 if the origin is
//! inside) for a box. A cell takes the tag of the object with the smallest such
//! distance among the objects occupying it. Ties go to the object processed
//! first; the processing order is landmarks, then agents, then boxes, each in
//! scan order.

use serde::{Deserialize, Serialize};

use crate::complex::MAX_OBSERVATION_LANDMARKS;

/// Cells per side of the grid.
pub const GRID: usize = 30;
/// Channels of the grid.
pub const CHANNELS: usize = 4;
/// Sensor range d, metres.
pub const SENSOR_RANGE: f32 = 15.0;
/// Radius of an agent disk, metres.
pub const AGENT_RADIUS: f32 = 1.0;
/// Length of one encoded observation (`CHANNELS * GRID * GRID`).
pub const OBS_LEN: usize = CHANNELS * GRID * GRID;
/// Channel of a landmark not in the agent's complex.
pub const CH_UNDETECTED: usize = 0;
/// Channel of another agent.
pub const CH_AGENT: usize = 1;
/// Channel of an obstacle or wall.
pub const CH_OBSTACLE: usize = 2;
/// Channel of a landmark already in the agent's complex.
pub const CH_DETECTED: usize = 3;

/// Side of one grid cell, metres.
pub const CELL_SIZE_M: f32 = 1.0;

const HALF: f32 = GRID as f32 / 2.0; // 15.0
const CELLS: usize = GRID * GRID;

/// A landmark within sensor range, body frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanLandmark {
    /// Landmark id.
    pub id: u32,
    /// Forward offset, metres.
    pub x: f32,
    /// Leftward offset, metres.
    pub y: f32,
    /// True when no obstacle blocks the segment agent -> landmark: only such
    /// landmarks form an observation.
    pub in_sight: bool,
}

/// An obstacle or wall box in the body frame: its four corners in
/// counter-clockwise order (seen from above, body frame), metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanBox {
    /// Corners `[x, y]`, counter-clockwise.
    pub corners: [[f32; 2]; 4],
    /// True for one of the arena's outer walls (false, and absent from the
    /// JSON, for an obstacle). The `lcx` layout draws both kinds alike; the
    /// GridSensor layout ([`crate::grid_sensor`]) draws a wall as its inner
    /// face only.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub wall: bool,
}

impl ScanBox {
    /// The box `[x_min, x_max] x [y_min, y_max]` of a frame rotated by `theta`
    /// (counter-clockwise) around and translated to `origin`, expressed in the
    /// body frame with pose `(origin, theta)`. Used to turn world boxes into
    /// body-frame boxes: pass the world AABB relative to the agent.
    ///
    /// `rel_min`/`rel_max` are the box's world-frame min/max corners minus the
    /// agent position; `cos`/`sin` are of the agent heading.
    pub fn from_world_aabb(rel_min: [f32; 2], rel_max: [f32; 2], cos: f32, sin: f32) -> Self {
        let world = [
            [rel_min[0], rel_min[1]],
            [rel_max[0], rel_min[1]],
            [rel_max[0], rel_max[1]],
            [rel_min[0], rel_max[1]],
        ];
        // body = R(-theta) * world: x' = c x + s y, y' = -s x + c y. A rotation
        // keeps counter-clockwise order.
        let mut corners = [[0.0f32; 2]; 4];
        for (c, w) in corners.iter_mut().zip(world.iter()) {
            *c = [cos * w[0] + sin * w[1], -sin * w[0] + cos * w[1]];
        }
        ScanBox {
            corners,
            wall: false,
        }
    }

    /// The same box, marked as an outer wall (`wall = true`) or not.
    pub fn with_wall(self, wall: bool) -> Self {
        ScanBox { wall, ..self }
    }

    /// Distance from the body-frame origin to the nearest point of the box
    /// (0 when the origin is inside).
    pub fn distance_to_origin(&self) -> f32 {
        let c = &self.corners;
        let mut inside = true;
        let mut best = f32::INFINITY;
        for i in 0..4 {
            let a = c[i];
            let b = c[(i + 1) % 4];
            let e = [b[0] - a[0], b[1] - a[1]];
            // origin relative to a
            let p = [-a[0], -a[1]];
            // counter-clockwise polygon: inside is to the left of every edge
            let cross = e[0] * p[1] - e[1] * p[0];
            if cross < 0.0 {
                inside = false;
            }
            let ee = e[0] * e[0] + e[1] * e[1];
            let t = if ee > 0.0 {
                ((p[0] * e[0] + p[1] * e[1]) / ee).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let dx = p[0] - t * e[0];
            let dy = p[1] - t * e[1];
            best = best.min(dx * dx + dy * dy);
        }
        if inside { 0.0 } else { best.sqrt() }
    }
}

/// What the sensor returns, body frame. Landmarks, agents and boxes reach
/// as far as the world's encoder layout needs
/// ([`crate::grid_sensor::EncoderLayout::scan_range`]: [`SENSOR_RANGE`] for
/// `lcx`, about 22.2 m for `gridsensor`); only landmarks within
/// [`SENSOR_RANGE`] and in line of sight are marked `in_sight`, so only
/// they can be observed.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scan {
    /// Landmarks within range (destroyed ones are never included).
    pub landmarks: Vec<ScanLandmark>,
    /// Centres `[x, y]` of other agents whose disk reaches into range.
    pub agents: Vec<[f32; 2]>,
    /// `agent_headings[k]`: the heading of `agents[k]` relative to this
    /// agent, radians, counter-clockwise (the GridSensor layout draws other
    /// agents as squares turned with them). Missing entries count as 0, so
    /// an older sim that sends none still decodes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub agent_headings: Vec<f32>,
    /// Obstacle and wall boxes whose nearest point is within range.
    pub obstacles: Vec<ScanBox>,
}

impl Scan {
    /// Ids of the landmarks in line of sight: one observation. When more
    /// than [`MAX_OBSERVATION_LANDMARKS`] are in sight (never on the default
    /// maps), the nearest ones, ties broken by id.
    pub fn visible_ids(&self) -> Vec<u32> {
        let mut ids = Vec::new();
        self.visible_ids_into(&mut ids);
        ids
    }

    /// [`Scan::visible_ids`] into a reused buffer (cleared first).
    pub fn visible_ids_into(&self, ids: &mut Vec<u32>) {
        ids.clear();
        let in_sight = self.landmarks.iter().filter(|l| l.in_sight);
        if in_sight.clone().count() <= MAX_OBSERVATION_LANDMARKS {
            ids.extend(in_sight.map(|l| l.id));
            return;
        }
        let mut near: Vec<(f32, u32)> = in_sight.map(|l| (l.x * l.x + l.y * l.y, l.id)).collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        ids.extend(near[..MAX_OBSERVATION_LANDMARKS].iter().map(|&(_, id)| id));
    }
}

/// `f32::floor` without the libm call (baseline x86-64 has no SSE4.1
/// `roundss`); NaN, infinities and huge values pass through unchanged.
#[inline]
#[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN takes the early return
pub(crate) fn ffloor(v: f32) -> f32 {
    if !(v.abs() < 1.0e9) {
        return v;
    }
    let t = v as i32 as f32;
    if t > v { t - 1.0 } else { t }
}

#[inline]
pub(crate) fn fceil(v: f32) -> f32 {
    -ffloor(-v)
}

#[inline]
/// The bounding box `(x_lo, x_hi, y_lo, y_hi)` of a quadrilateral.
pub(crate) fn quad_bounds(c: &[[f32; 2]; 4]) -> (f32, f32, f32, f32) {
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    for p in c {
        x_lo = x_lo.min(p[0]);
        x_hi = x_hi.max(p[0]);
        y_lo = y_lo.min(p[1]);
        y_hi = y_hi.max(p[1]);
    }
    (x_lo, x_hi, y_lo, y_hi)
}

/// True when every edge of the quadrilateral runs along an axis (its
/// bounding box is the quadrilateral itself).
pub(crate) fn quad_axis_aligned(c: &[[f32; 2]; 4]) -> bool {
    (0..4).all(|k| {
        let p = c[k];
        let q = c[(k + 1) % 4];
        p[0] == q[0] || p[1] == q[1]
    })
}

/// The y-extent `(lo, hi)` of the convex quadrilateral `c` clipped to the
/// strip `bot <= x <= top` (`lo > hi` when they do not meet). Both
/// encoders rasterise rotated boxes with it, one strip of cells at a time.
pub(crate) fn strip_extent(c: &[[f32; 2]; 4], bot: f32, top: f32) -> (f32, f32) {
    let mut ya = f32::INFINITY;
    let mut yb = f32::NEG_INFINITY;
    for k in 0..4 {
        let p = c[k];
        let q = c[(k + 1) % 4];
        if p[0] >= bot && p[0] <= top {
            ya = ya.min(p[1]);
            yb = yb.max(p[1]);
        }
        if p[0] != q[0] {
            for xb in [bot, top] {
                if (xb - p[0]) * (xb - q[0]) < 0.0 {
                    let y = p[1] + (xb - p[0]) / (q[0] - p[0]) * (q[1] - p[1]);
                    ya = ya.min(y);
                    yb = yb.max(y);
                }
            }
        }
    }
    (ya, yb)
}

fn cell_index(row: usize, col: usize) -> usize {
    row * GRID + col
}

/// Whether the centre of cell `(row, col)` lies within sensor range.
#[inline]
/// Body-frame centre of cell `(row, col)`: `(forward, left)` in metres
/// (`(14.5 - row, 14.5 - col)`; row 0 is the farthest ahead, column 0 the
/// leftmost).
pub fn cell_centre(row: usize, col: usize) -> (f32, f32) {
    (
        (HALF - 0.5 - row as f32) * CELL_SIZE_M,
        (HALF - 0.5 - col as f32) * CELL_SIZE_M,
    )
}

pub const fn cell_in_range(row: usize, col: usize) -> bool {
    let cx = HALF - 0.5 - row as f32;
    let cy = HALF - 0.5 - col as f32;
    cx * cx + cy * cy <= SENSOR_RANGE * SENSOR_RANGE
}

/// 1 for the cells whose centre is within range, row-major.
const RANGE_MASK: [u8; CELLS] = {
    let mut m = [0u8; CELLS];
    let mut i = 0;
    while i < CELLS {
        m[i] = cell_in_range(i / GRID, i % GRID) as u8;
        i += 1;
    }
    m
};

/// Row/column ranges (inclusive lo, exclusive hi) of the cells whose squares
/// overlap the open interval box `(x_lo, x_hi) x (y_lo, y_hi)`, clipped to
/// the grid. Empty ranges come back as `lo >= hi`.
#[inline]
#[allow(clippy::neg_cmp_op_on_partial_ord)] // written so that NaN gives an empty span
fn cell_span(x_lo: f32, x_hi: f32, y_lo: f32, y_hi: f32) -> (usize, usize, usize, usize) {
    // cell row r spans x in [14 - r, 15 - r]; it overlaps (x_lo, x_hi) when
    // 15 - r > x_lo and 14 - r < x_hi, i.e. r < 15 - x_lo and r > 14 - x_hi.
    let span = |lo: f32, hi: f32| -> (usize, usize) {
        let a = HALF - 1.0 - hi; // r > a
        let b = HALF - lo; // r < b
        let r_lo = (ffloor(a) + 1.0).max(0.0);
        let r_hi = fceil(b).min(GRID as f32);
        if !(r_lo < r_hi) {
            return (0, 0);
        }
        (r_lo as usize, r_hi as usize)
    };
    let (r0, r1) = span(x_lo, x_hi);
    let (c0, c1) = span(y_lo, y_hi);
    (r0, r1, c0, c1)
}

struct Canvas {
    dist: [f32; CELLS],
    tag: [u8; CELLS],
}

impl Canvas {
    fn new() -> Self {
        Canvas {
            dist: [f32::INFINITY; CELLS],
            tag: [u8::MAX; CELLS],
        }
    }
    #[inline]
    fn mark(&mut self, i: usize, d: f32, ch: u8) {
        if d < self.dist[i] {
            self.dist[i] = d;
            self.tag[i] = ch;
        }
    }
}

/// Encode a scan into `out` (length [`OBS_LEN`], CHW `[4, 30, 30]`),
/// overwriting it. `detected(id)` says whether landmark `id` is in the
/// agent's complex (channel 3) or not (channel 0).
///
/// Cost is proportional to the cells each object covers (each object visits
/// only the cells of its bounding box), plus one pass over the 900 cells.
///
/// Objects with a non-finite coordinate are ignored.
///
/// # Panics
/// If `out.len() != OBS_LEN`.
pub fn encode_into(scan: &Scan, detected: impl Fn(u32) -> bool, out: &mut [f32]) {
    assert_eq!(
        out.len(),
        OBS_LEN,
        "encoder output must have {OBS_LEN} floats"
    );
    let mut cv = Canvas::new();
    cv.mark_landmarks(&scan.landmarks, detected);
    cv.mark_agents(&scan.agents);
    cv.mark_obstacles(&scan.obstacles);
    cv.write_planes(out);
}

impl Canvas {
    /// Each landmark marks the one cell it lies in, on channel 3 when
    /// `detected` says so, else channel 0.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-safe comparisons
    fn mark_landmarks(&mut self, landmarks: &[ScanLandmark], detected: impl Fn(u32) -> bool) {
        for l in landmarks {
            let (x, y) = (l.x, l.y);
            let fr = ffloor(HALF - x);
            let fc = ffloor(HALF - y);
            if !(fr >= 0.0 && fr < GRID as f32 && fc >= 0.0 && fc < GRID as f32) {
                continue;
            }
            let ch = if detected(l.id) {
                CH_DETECTED
            } else {
                CH_UNDETECTED
            } as u8;
            let d = (x * x + y * y).sqrt();
            self.mark(cell_index(fr as usize, fc as usize), d, ch);
        }
    }

    /// Each robot marks the cells its disk of [`AGENT_RADIUS`] overlaps.
    fn mark_agents(&mut self, agents: &[[f32; 2]]) {
        for a in agents {
            let (x, y) = (a[0], a[1]);
            if !(x.is_finite() && y.is_finite()) {
                continue;
            }
            let r = AGENT_RADIUS;
            let d = ((x * x + y * y).sqrt() - r).max(0.0);
            let (r0, r1, c0, c1) = cell_span(x - r, x + r, y - r, y + r);
            for row in r0..r1 {
                let top = HALF - row as f32; // x max of the cell
                let bot = top - 1.0;
                let dx = if x > top {
                    x - top
                } else if x < bot {
                    bot - x
                } else {
                    0.0
                };
                for col in c0..c1 {
                    let left = HALF - col as f32; // y max of the cell
                    let right = left - 1.0;
                    let dy = if y > left {
                        y - left
                    } else if y < right {
                        right - y
                    } else {
                        0.0
                    };
                    if dx * dx + dy * dy < r * r {
                        self.mark(cell_index(row, col), d, CH_AGENT as u8);
                    }
                }
            }
        }
    }

    /// Each obstacle marks the cells whose interior overlaps its box's.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-safe comparisons
    fn mark_obstacles(&mut self, obstacles: &[ScanBox]) {
        for b in obstacles {
            let c = &b.corners;
            if !c.iter().all(|p| p[0].is_finite() && p[1].is_finite()) {
                continue;
            }
            let (x_lo, x_hi, y_lo, y_hi) = quad_bounds(c);
            let (r0, r1, c0, c1) = cell_span(x_lo, x_hi, y_lo, y_hi);
            if r0 >= r1 || c0 >= c1 {
                continue;
            }
            let d = b.distance_to_origin();
            let axis_aligned = quad_axis_aligned(c);
            for row in r0..r1 {
                let top = HALF - row as f32;
                let bot = top - 1.0;
                let (cs, ce) = if axis_aligned {
                    (c0, c1)
                } else {
                    // a convex set, so a cell of the row overlaps the box's interior
                    // exactly when its y-interval overlaps that extent (strictly).
                    let (ya, yb) = strip_extent(c, bot, top);
                    if !(ya < yb) {
                        continue;
                    }
                    let (_, _, cs, ce) = cell_span(0.0, 0.0, ya, yb);
                    (cs.max(c0), ce.min(c1))
                };
                for col in cs..ce {
                    self.mark(cell_index(row, col), d, CH_OBSTACLE as u8);
                }
            }
        }
    }

    /// Out-of-range cells get no tag; then one branch-free pass per channel
    /// writes the one-hot planes.
    fn write_planes(self, out: &mut [f32]) {
        let mut tag = self.tag;
        for (t, m) in tag.iter_mut().zip(RANGE_MASK.iter()) {
            if *m == 0 {
                *t = u8::MAX;
            }
        }
        for (ch, plane) in out.chunks_exact_mut(CELLS).enumerate() {
            let ch = ch as u8;
            for (o, t) in plane.iter_mut().zip(tag.iter()) {
                *o = if *t == ch { 1.0 } else { 0.0 };
            }
        }
    }
}

/// [`encode_into`] into a fresh vector.
pub fn encode(scan: &Scan, detected: impl Fn(u32) -> bool) -> Vec<f32> {
    let mut out = vec![0.0; OBS_LEN];
    encode_into(scan, detected, &mut out);
    out
}

#[cfg(test)]
mod tests;
