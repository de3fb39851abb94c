//! Pictures (the `render` feature): a map file as a bird's-eye PNG, and an
//! encoded observation (a debugging aid for people checking the sensor grid).

use std::path::Path;

use lcx_proto::grid_sensor::{EncoderLayout, gs_cell_index};
use lcx_proto::sensor::{
    CH_AGENT, CH_DETECTED, CH_OBSTACLE, CH_UNDETECTED, GRID, OBS_LEN, cell_in_range,
};

use crate::SimError;
use crate::scenario::MapFile;

impl MapFile {
    /// Render to a PNG: obstacles grey, live landmarks blue, destroyed ones
    /// red, start poses green with a heading stroke. `scale` pixels per metre.
    pub fn render_png(&self, path: &Path, scale: f32) -> Result<(), SimError> {
        use plotters::prelude::*;
        let a = self.arena;
        let margin = 10.0;
        let w = ((a.width() + 2.0 * margin) * scale).ceil() as u32;
        let h = ((a.height() + 2.0 * margin) * scale).ceil() as u32;
        let to_px = |x: f32, y: f32| -> (i32, i32) {
            (
                ((x - a.x_min + margin) * scale).round() as i32,
                ((a.y_max - y + margin) * scale).round() as i32,
            )
        };
        let err = |e: DrawingAreaErrorKind<_>| SimError::Render {
            path: path.to_path_buf(),
            source: Box::new(e),
        };
        let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        // walls
        root.draw(&Rectangle::new(
            [to_px(a.x_min, a.y_max), to_px(a.x_max, a.y_min)],
            ShapeStyle::from(&BLACK).stroke_width(3),
        ))
        .map_err(err)?;
        let grey = RGBColor(140, 140, 140);
        for o in &self.obstacles {
            root.draw(&Rectangle::new(
                [to_px(o.x_min, o.y_max), to_px(o.x_max, o.y_min)],
                grey.filled(),
            ))
            .map_err(err)?;
        }
        let r = (0.9 * scale).max(2.0) as i32;
        for l in &self.landmarks {
            let p = to_px(l.x, l.y);
            if l.destroyed {
                root.draw(&Cross::new(p, r, ShapeStyle::from(&RED).stroke_width(2)))
                    .map_err(err)?;
            } else {
                root.draw(&Circle::new(p, r, BLUE.filled())).map_err(err)?;
            }
        }
        let green = RGBColor(0, 160, 0);
        for s in &self.starts {
            let p = to_px(s.x, s.y);
            root.draw(&Circle::new(p, (2.0 * scale) as i32, green.filled()))
                .map_err(err)?;
            let q = to_px(s.x + 8.0 * s.theta.cos(), s.y + 8.0 * s.theta.sin());
            root.draw(&PathElement::new(
                vec![p, q],
                ShapeStyle::from(&green).stroke_width(3),
            ))
            .map_err(err)?;
            // sensor footprint
            root.draw(&Circle::new(
                p,
                (lcx_proto::sensor::SENSOR_RANGE * scale) as i32,
                ShapeStyle::from(&green).stroke_width(1),
            ))
            .map_err(err)?;
        }
        root.present().map_err(err)?;
        Ok(())
    }
}

/// Render one `[4, 30, 30]` observation encoded in `layout` as a bird's-eye
/// picture, heading up and left on the left, whatever the layout's index
/// order: undetected landmark blue, agent green, obstacle/wall grey,
/// detected landmark orange, empty in-range cells white, out-of-range cells
/// (the `lcx` layout's corners) light grey; the agent itself is the black
/// dot in the centre.
pub fn render_observation_png(
    obs: &[f32],
    layout: EncoderLayout,
    path: &Path,
    cell_px: u32,
) -> Result<(), SimError> {
    use plotters::prelude::*;
    if obs.len() != OBS_LEN {
        return Err(SimError::ObservationLength { got: obs.len() });
    }
    let side = GRID as u32 * cell_px;
    let err = |e: DrawingAreaErrorKind<_>| SimError::Render {
        path: path.to_path_buf(),
        source: Box::new(e),
    };
    let root = BitMapBackend::new(path, (side, side)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let colours = [
        (CH_UNDETECTED, RGBColor(30, 80, 230)),
        (CH_AGENT, RGBColor(0, 170, 0)),
        (CH_OBSTACLE, RGBColor(110, 110, 110)),
        (CH_DETECTED, RGBColor(250, 140, 0)),
    ];
    let cells = GRID * GRID;
    for row in 0..GRID {
        for col in 0..GRID {
            // picture row 0 is the farthest ahead, column 0 the farthest left
            let (i, in_range) = match layout {
                EncoderLayout::Lcx => (row * GRID + col, cell_in_range(row, col)),
                EncoderLayout::GridSensor => (gs_cell_index(GRID - 1 - col, GRID - 1 - row), true),
            };
            let mut colour = if in_range {
                WHITE
            } else {
                RGBColor(225, 225, 225)
            };
            for (ch, c) in colours {
                if obs[ch * cells + i] != 0.0 {
                    colour = c;
                }
            }
            let (x0, y0) = ((col as u32 * cell_px) as i32, (row as u32 * cell_px) as i32);
            let (x1, y1) = (x0 + cell_px as i32 - 1, y0 + cell_px as i32 - 1);
            root.draw(&Rectangle::new([(x0, y0), (x1, y1)], colour.filled()))
                .map_err(err)?;
        }
    }
    let c = (side / 2) as i32;
    root.draw(&Circle::new(
        (c, c),
        (cell_px / 3).max(2) as i32,
        BLACK.filled(),
    ))
    .map_err(err)?;
    root.draw(&PathElement::new(
        vec![(c, c), (c, c - 2 * cell_px as i32)],
        ShapeStyle::from(&BLACK).stroke_width(2),
    ))
    .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}
