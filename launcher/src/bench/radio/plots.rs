//! The range sweep's plots: base-known c0 against ticks with shaded 95%
//! bands, and base and union c0 at the end as bars with CI.

use std::path::Path;

use anyhow::Context;
use lcx_proto::server_api::Curve;
use plotters::prelude::*;

use super::{Group, base_counts_at};
use crate::plot::{COLOURS, Chart, draw_band, draw_legend};
use crate::stats::mean_ci;

/// Points per line of [`base_vs_ticks`].
const GRID_POINTS: u64 = 120;

/// The curves of one range and policy, in seed order.
pub struct Series<'a> {
    pub range: &'a str,
    pub policy: &'a str,
    pub curves: Vec<&'a Curve>,
}

/// Distinct values of `f` over `items`, in first-seen order.
fn distinct<'a, T>(items: &'a [T], f: impl Fn(&'a T) -> &'a str) -> Vec<&'a str> {
    let mut out: Vec<&str> = Vec::new();
    for item in items {
        let v = f(item);
        if !out.contains(&v) {
            out.push(v);
        }
    }
    out
}

/// `(x, mean, half-width)` points of a mean line and its 95% band.
type Band = Vec<(f64, f64, f64)>;

/// The band of base-known c0 at ticks 0..=`ticks`.
fn band(curves: &[&Curve], ticks: u64) -> Band {
    if curves.is_empty() {
        return Vec::new();
    }
    (0..=GRID_POINTS)
        .map(|i| {
            let t = ticks * i / GRID_POINTS;
            let vals: Vec<f64> = curves
                .iter()
                .map(|c| base_counts_at(c, t)[0] as f64)
                .collect();
            let (m, h) = mean_ci(&vals);
            (t as f64, m, h)
        })
        .collect()
}

/// Base-known c0 against ticks: a panel per policy, a mean line and its
/// 95% band per range, the same y axis in every panel.
pub fn base_vs_ticks(path: &Path, series: &[Series], ticks: u64) -> anyhow::Result<()> {
    let policies = distinct(series, |s| s.policy);
    let ranges = distinct(series, |s| s.range);
    let bands: Vec<(&Series, Band)> = series.iter().map(|s| (s, band(&s.curves, ticks))).collect();
    let y_max = bands
        .iter()
        .flat_map(|(_, b)| b.iter().map(|&(_, m, h)| m + h))
        .fold(1.0, f64::max);
    let root =
        BitMapBackend::new(path, (750 * policies.len().max(1) as u32, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, policies.len().max(1)));
    for (panel, policy) in panels.iter().zip(&policies) {
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{policy}: 0-simplices known at the base"),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..ticks.max(1) as f64, 0.0..y_max * 1.05)?;
        chart
            .configure_mesh()
            .x_desc("sim ticks")
            .y_desc("base c0")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .draw()?;
        for (s, b) in bands.iter().filter(|(s, _)| s.policy == *policy) {
            let ri = ranges.iter().position(|r| *r == s.range).unwrap_or(0);
            if !b.is_empty() {
                draw_band(&mut chart, b, COLOURS[ri % COLOURS.len()], s.range)?;
            }
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Colours of the base's and the union's bars.
const BASE_COLOUR: RGBColor = COLOURS[1];
const UNION_COLOUR: RGBColor = COLOURS[4];

/// Base and union c0 at the end: a panel per policy, a pair of bars per
/// range with 95% CI bars, the same y axis in every panel.
pub fn union_vs_base(path: &Path, groups: &[Group]) -> anyhow::Result<()> {
    let policies = distinct(groups, |g| g.policy);
    let ranges = distinct(groups, |g| g.condition.label.as_str());
    let y_max = groups
        .iter()
        .flat_map(|g| [g.measured.base_end[0], g.measured.union_end[0]])
        .filter(|e| e.mean.is_finite())
        .map(|e| e.mean + e.ci95)
        .fold(1.0, f64::max);
    let panel_width = 150 * ranges.len().max(2) as u32 + 160;
    let root = BitMapBackend::new(path, (panel_width * policies.len().max(1) as u32, 520))
        .into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, policies.len().max(1)));
    let n = ranges.len().max(1);
    for (panel, policy) in panels.iter().zip(&policies) {
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{policy}: c0 at the end"), ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5..n as f64 - 0.5, 0.0..y_max * 1.25)?;
        let label = |x: &f64| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                ranges
                    .get(i as usize)
                    .map_or(String::new(), |r| (*r).into())
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n)
            .x_label_formatter(&label)
            .y_label_formatter(&|y| format!("{y:.0}"))
            .y_desc("c0")
            .draw()?;
        let mine: Vec<&Group> = groups.iter().filter(|g| g.policy == *policy).collect();
        for (side, colour, name) in [(-1.0, BASE_COLOUR, "base"), (1.0, UNION_COLOUR, "union")] {
            let bars: Vec<(f64, f64, f64)> = mine
                .iter()
                .filter_map(|g| {
                    let i = ranges.iter().position(|r| *r == g.condition.label)?;
                    let e = if side < 0.0 {
                        g.measured.base_end[0]
                    } else {
                        g.measured.union_end[0]
                    };
                    e.mean
                        .is_finite()
                        .then_some((i as f64 + side * 0.19, e.mean, e.ci95))
                })
                .collect();
            draw_bars(&mut chart, &bars, colour, name)?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Bars centred at `(x, mean, half-width)` with their CI bars, labelled
/// `name` in the legend.
fn draw_bars(
    chart: &mut Chart,
    bars: &[(f64, f64, f64)],
    colour: RGBColor,
    name: &str,
) -> anyhow::Result<()> {
    chart
        .draw_series(
            bars.iter().map(|&(x, m, _)| {
                Rectangle::new([(x - 0.17, 0.0), (x + 0.17, m)], colour.filled())
            }),
        )?
        .label(name.to_owned())
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], colour.filled()));
    chart.draw_series(
        bars.iter()
            .map(|&(x, m, h)| ErrorBar::new_vertical(x, (m - h).max(0.0), m, m + h, BLACK, 8)),
    )?;
    Ok(())
}
