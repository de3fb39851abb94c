//! The sweep's plots: counts at N per condition with CI bars, and counts
//! against observations with shaded CI bands.

use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;

use super::aggregate::{Curves, at_budget};
use super::{Condition, PolicyChoice};
use crate::plot::{COLOURS, draw_band, draw_legend, legend_line};
use crate::stats::mean_ci;

/// Counts at N per condition, one panel per dimension, CI bars per policy.
pub fn plot_at(
    path: &Path,
    conds: &[&Condition],
    pols: &[PolicyChoice],
    curves: &Curves,
    n_obs: usize,
    xname: &str,
) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1500, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 3));
    let xs: Vec<f64> = conds.iter().map(|c| c.x).collect();
    let (x_min, x_max) = (
        xs.iter().cloned().fold(f64::INFINITY, f64::min),
        xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
    );
    let pad = ((x_max - x_min) * 0.08).max(0.5 * (x_max.abs() + 1.0) * 0.05);
    for (k, panel) in panels.iter().enumerate() {
        let mut y_max: f64 = 1.0;
        let mut series = Vec::new();
        for (pi, p) in pols.iter().enumerate() {
            let mut pts = Vec::new();
            for c in conds {
                let runs = &curves[&(c.label.clone(), p.label().to_owned())];
                let vals = at_budget(runs, n_obs, k);
                let (m, h) = mean_ci(&vals);
                if m.is_finite() {
                    y_max = y_max.max(m + h);
                    pts.push((c.x, m, h));
                }
            }
            series.push((pi, p, pts));
        }
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{k}-simplices at {n_obs} observations"),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d((x_min - pad)..(x_max + pad), 0.0..y_max * 1.1)?;
        chart.configure_mesh().x_desc(xname).draw()?;
        for (pi, p, pts) in series {
            let colour = COLOURS[pi % COLOURS.len()];
            let offset = (pi as f64 - (pols.len() as f64 - 1.0) / 2.0) * pad * 0.15;
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|&(x, m, _)| (x + offset, m)),
                    colour.stroke_width(2),
                ))?
                .label(p.label().to_owned())
                .legend(legend_line(colour));
            chart.draw_series(pts.iter().map(|&(x, m, h)| {
                ErrorBar::new_vertical(x + offset, m - h, m, m + h, colour.filled(), 8)
            }))?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Counts vs observations for one condition, mean line and shaded 95% band per policy.
pub fn plot_curves(
    path: &Path,
    c: &Condition,
    pols: &[PolicyChoice],
    curves: &Curves,
    n_obs: usize,
) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1500, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 3));
    for (k, panel) in panels.iter().enumerate() {
        let mut bands = Vec::new();
        let mut y_max: f64 = 1.0;
        for (pi, p) in pols.iter().enumerate() {
            let runs = &curves[&(c.label.clone(), p.label().to_owned())];
            let len = runs
                .iter()
                .map(|r| r.counts.len().min(n_obs))
                .min()
                .unwrap_or(0);
            let mut band = Vec::with_capacity(len);
            for i in 0..len {
                let vals: Vec<f64> = runs.iter().map(|r| r.counts[i][k] as f64).collect();
                let (m, h) = mean_ci(&vals);
                y_max = y_max.max(m + h);
                band.push((i as f64 + 1.0, m, h));
            }
            bands.push((pi, p, band));
        }
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{}: {k}-simplices", c.label), ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..n_obs as f64, 0.0..y_max * 1.05)?;
        chart.configure_mesh().x_desc("observations").draw()?;
        for (pi, p, band) in bands {
            draw_band(&mut chart, &band, COLOURS[pi % COLOURS.len()], p.label())?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
