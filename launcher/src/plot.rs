//! The curve of a run as CSV and as a PNG plot of simplices vs observations,
//! and the drawing pieces every plot of the launcher shares (series colours,
//! a mean line with its CI band, the legend).

use std::path::Path;

use anyhow::Context;

use lcx_proto::preset::WorldPreset;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// `curve.csv`: one `#` line naming the world's drive and encoder layout,
/// then [`Curve::to_csv`] (requests and bytes are the server's cumulative
/// observation requests and request bytes when that observation was
/// committed; b0 and b1 the complex's Betti numbers then, empty when the
/// server keeps none; tick the sim tick the observation was made at, empty
/// when its agent did not say).
///
/// [`Curve::to_csv`]: lcx_proto::server_api::Curve::to_csv
pub fn curve_csv(curve: &lcx_proto::server_api::Curve, preset: &WorldPreset) -> String {
    format!(
        "# lcx curve: drive={} encoder={}\n{}",
        preset.drive,
        preset.encoder,
        curve.to_csv()
    )
}

/// Simplices of each dimension against observations received by the server.
pub fn curve_png(counts: &[[u64; 3]], title: &str, path: &Path) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let x_max = counts.len().max(1) as u64;
    let y_max = counts
        .iter()
        .flat_map(|c| c.iter().copied())
        .max()
        .unwrap_or(1)
        .max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(0u64..x_max, 0u64..(y_max + y_max / 10 + 1))?;
    chart
        .configure_mesh()
        .x_desc("observations received by the server")
        .y_desc("simplices")
        .draw()?;
    const DIM_COLOURS: [RGBColor; 3] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
    ];
    for (dim, colour) in DIM_COLOURS.iter().enumerate() {
        chart
            .draw_series(LineSeries::new(
                counts
                    .iter()
                    .enumerate()
                    .map(|(i, c)| (i as u64 + 1, c[dim])),
                colour.stroke_width(2),
            ))?
            .label(format!("{dim}-simplices"))
            .legend(legend_line(*colour));
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Colours of the series (policies), in order.
pub const COLOURS: [RGBColor; 5] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
];

/// A plot with f64 axes on a PNG.
pub type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The legend's sample of a line series in `colour`.
pub fn legend_line(colour: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
}

/// A mean line over its shaded 95% band, `(x, mean, half-width)` points,
/// labelled `label` in the legend.
pub fn draw_band(
    chart: &mut Chart,
    band: &[(f64, f64, f64)],
    colour: RGBColor,
    label: &str,
) -> anyhow::Result<()> {
    let mut poly: Vec<(f64, f64)> = band.iter().map(|&(x, m, h)| (x, m + h)).collect();
    poly.extend(band.iter().rev().map(|&(x, m, h)| (x, (m - h).max(0.0))));
    chart.draw_series(std::iter::once(Polygon::new(
        poly,
        colour.mix(0.2).filled(),
    )))?;
    chart
        .draw_series(LineSeries::new(
            band.iter().map(|&(x, m, _)| (x, m)),
            colour.stroke_width(2),
        ))?
        .label(label.to_owned())
        .legend(legend_line(colour));
    Ok(())
}

/// The legend box at `position`.
pub fn draw_legend<'a, 'b: 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, CT>,
    position: SeriesLabelPosition,
) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}
