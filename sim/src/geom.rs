//! Small exact geometry for axis-aligned boxes.

use lcx_proto::sim_api::Rect;

/// Whether the closed segment `a -> b` passes through the **interior** of
/// `r` (slab test). Grazing an edge or a corner does not count.
pub fn segment_hits_rect(a: [f32; 2], b: [f32; 2], r: &Rect) -> bool {
    let mut t0 = 0.0f32;
    let mut t1 = 1.0f32;
    let lo = [r.x_min, r.y_min];
    let hi = [r.x_max, r.y_max];
    for k in 0..2 {
        let d = b[k] - a[k];
        if d == 0.0 {
            if !(a[k] > lo[k] && a[k] < hi[k]) {
                return false;
            }
        } else {
            let inv = 1.0 / d;
            let mut ta = (lo[k] - a[k]) * inv;
            let mut tb = (hi[k] - a[k]) * inv;
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 >= t1 {
                return false;
            }
        }
    }
    t0 < t1
}

/// Distance from point `p` to the closed rectangle `r` (0 inside).
pub fn point_rect_distance(p: [f32; 2], r: &Rect) -> f32 {
    let dx = (r.x_min - p[0]).max(0.0).max(p[0] - r.x_max);
    let dy = (r.y_min - p[1]).max(0.0).max(p[1] - r.y_max);
    (dx * dx + dy * dy).sqrt()
}

/// Whether two rectangles overlap with positive area, after growing `a` by `gap`.
pub fn rects_overlap(a: &Rect, b: &Rect, gap: f32) -> bool {
    a.x_min - gap < b.x_max
        && b.x_min < a.x_max + gap
        && a.y_min - gap < b.y_max
        && b.y_min < a.y_max + gap
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(x0: f32, y0: f32, x1: f32, y1: f32) -> Rect {
        Rect {
            x_min: x0,
            y_min: y0,
            x_max: x1,
            y_max: y1,
        }
    }

    #[test]
    fn segment_rect() {
        let b = r(0.0, 0.0, 2.0, 2.0);
        assert!(segment_hits_rect([-1.0, 1.0], [3.0, 1.0], &b));
        assert!(segment_hits_rect([-1.0, -1.0], [3.0, 3.0], &b));
        assert!(!segment_hits_rect([-1.0, 2.0], [3.0, 2.0], &b)); // along an edge
        assert!(!segment_hits_rect([-1.0, 1.0], [0.0, 1.0], &b)); // stops at the edge
        assert!(!segment_hits_rect([-1.0, 3.0], [3.0, 3.5], &b));
        assert!(!segment_hits_rect([-1.0, 1.0], [-0.5, 1.0], &b));
        assert!(segment_hits_rect([1.0, 5.0], [1.0, -5.0], &b)); // vertical
        assert!(!segment_hits_rect([-1.0, 1.0], [1.0, 3.0], &b)); // through the corner (0,2)... grazes
        assert!(segment_hits_rect([0.5, 0.5], [0.6, 0.6], &b)); // inside
    }

    #[test]
    fn distances() {
        let b = r(0.0, 0.0, 2.0, 2.0);
        assert_eq!(point_rect_distance([1.0, 1.0], &b), 0.0);
        assert_eq!(point_rect_distance([5.0, 1.0], &b), 3.0);
        assert_eq!(point_rect_distance([5.0, 6.0], &b), 5.0);
        assert!(rects_overlap(&b, &r(1.0, 1.0, 3.0, 3.0), 0.0));
        assert!(!rects_overlap(&b, &r(2.0, 0.0, 3.0, 3.0), 0.0));
        assert!(rects_overlap(&b, &r(2.5, 0.0, 3.0, 3.0), 1.0));
    }
}
