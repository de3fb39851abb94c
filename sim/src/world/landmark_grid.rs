//! Live landmarks bucketed on a grid, for the scan's range queries.

use super::WALL_THICKNESS;
use crate::scenario::MapFile;

/// Live landmarks bucketed on a grid of cells at least as wide as the
/// widest query (the scan range), so a query reads 3 x 3 cells.
pub(super) struct LandmarkGrid {
    cell: f32,
    x0: f32,
    y0: f32,
    nx: usize,
    ny: usize,
    cells: Vec<Vec<(u32, [f32; 2])>>,
}

impl LandmarkGrid {
    pub(super) fn new(map: &MapFile, cell: f32) -> Self {
        let a = map.arena;
        let nx = ((a.width() + 2.0 * WALL_THICKNESS) / cell).ceil() as usize + 1;
        let ny = ((a.height() + 2.0 * WALL_THICKNESS) / cell).ceil() as usize + 1;
        let mut g = LandmarkGrid {
            cell,
            x0: a.x_min - WALL_THICKNESS,
            y0: a.y_min - WALL_THICKNESS,
            nx,
            ny,
            cells: vec![Vec::new(); nx * ny],
        };
        for l in map.landmarks.iter().filter(|l| !l.destroyed) {
            let (ix, iy) = g.key([l.x, l.y]);
            g.cells[iy * nx + ix].push((l.id, [l.x, l.y]));
        }
        g
    }
    fn key(&self, p: [f32; 2]) -> (usize, usize) {
        let ix = ((p[0] - self.x0) / self.cell)
            .floor()
            .clamp(0.0, (self.nx - 1) as f32) as usize;
        let iy = ((p[1] - self.y0) / self.cell)
            .floor()
            .clamp(0.0, (self.ny - 1) as f32) as usize;
        (ix, iy)
    }
    pub(super) fn for_each_near(&self, p: [f32; 2], mut f: impl FnMut(u32, [f32; 2])) {
        let (ix, iy) = self.key(p);
        for y in iy.saturating_sub(1)..=(iy + 1).min(self.ny - 1) {
            for x in ix.saturating_sub(1)..=(ix + 1).min(self.nx - 1) {
                for &(id, q) in &self.cells[y * self.nx + x] {
                    f(id, q);
                }
            }
        }
    }
}
