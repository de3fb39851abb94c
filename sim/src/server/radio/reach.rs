//! Who reaches whom at one tick: the pairwise reach table of the live
//! agents and each one's reach to the base station, computed at most once
//! per tick (on the first need) and kept until the tick ends or an agent
//! comes or goes.

use lcx_proto::radio::RadioSettings;
use lcx_proto::sim_api::Rect;

use crate::geom::segment_hits_rect;

/// The reach table of one tick.
#[derive(Default)]
pub(super) struct Reach {
    /// The tick the table holds; `None`: computed on the next need.
    at: Option<u64>,
    /// Agents (bodies) the table covers.
    n: usize,
    /// `n * n`, symmetric: agents `a` and `b`, both live, reach each other.
    pairs: Vec<bool>,
    /// The table computed before this one, and its size (for contacts).
    prev: Vec<bool>,
    prev_n: usize,
    /// Live agent `a` reaches the base station.
    base: Vec<bool>,
}

impl Reach {
    /// Whether the table is the one of `tick` over `n` agents.
    pub(super) fn holds(&self, tick: u64, n: usize) -> bool {
        self.at == Some(tick) && self.n == n
    }

    /// Computes the table again on its next need (an agent came or went).
    pub(super) fn invalidate(&mut self) {
        self.at = None;
    }

    /// Computes the table of `tick` for agents at `positions` (`live[a]`:
    /// agent `a` is on the air); returns the pairs that came into reach
    /// since the table before.
    pub(super) fn compute(
        &mut self,
        settings: &RadioSettings,
        obstacles: &[Rect],
        tick: u64,
        positions: &[[f32; 2]],
        live: &[bool],
    ) -> u64 {
        let n = positions.len();
        std::mem::swap(&mut self.pairs, &mut self.prev);
        self.prev_n = self.n;
        self.n = n;
        self.at = Some(tick);
        self.pairs.clear();
        self.pairs.resize(n * n, false);
        self.base.clear();
        self.base.extend(
            (0..n).map(|a| live[a] && reaches(settings, obstacles, positions[a], settings.base)),
        );
        let mut contacts = 0;
        for a in (0..n).filter(|&a| live[a]) {
            for b in (a + 1..n).filter(|&b| live[b]) {
                if reaches(settings, obstacles, positions[a], positions[b]) {
                    self.pairs[a * n + b] = true;
                    self.pairs[b * n + a] = true;
                    let before = b < self.prev_n && self.prev[a * self.prev_n + b];
                    contacts += u64::from(!before);
                }
            }
        }
        contacts
    }

    /// Agents `a` and `b` (both live when the table was made) reach each other.
    pub(super) fn pair(&self, a: usize, b: usize) -> bool {
        a < self.n && b < self.n && self.pairs[a * self.n + b]
    }

    /// Agent `a` (live when the table was made) reaches the base station.
    pub(super) fn base(&self, a: usize) -> bool {
        self.base.get(a).copied().unwrap_or(false)
    }
}

/// Whether radios at `a` and `b` reach each other:
/// [`RadioSettings::in_reach`] of their distance and of the obstacles whose
/// interior the segment between them crosses. Obstacles are counted only
/// while they can still matter: a pair past the range is out at once, and
/// counting stops at the first crossing that puts it out.
pub(super) fn reaches(
    settings: &RadioSettings,
    obstacles: &[Rect],
    a: [f32; 2],
    b: [f32; 2],
) -> bool {
    let distance = (b[0] - a[0]).hypot(b[1] - a[1]);
    if !settings.in_reach(distance, 0) {
        return false;
    }
    if settings.range_m.is_none() || settings.obstacle_factor >= 1.0 {
        return true;
    }
    let (x0, x1) = (a[0].min(b[0]), a[0].max(b[0]));
    let (y0, y1) = (a[1].min(b[1]), a[1].max(b[1]));
    let mut crossings = 0;
    for o in obstacles {
        let apart = o.x_max < x0 || o.x_min > x1 || o.y_max < y0 || o.y_min > y1;
        if !apart && segment_hits_rect(a, b, o) {
            crossings += 1;
            if !settings.in_reach(distance, crossings) {
                return false;
            }
        }
    }
    true
}
