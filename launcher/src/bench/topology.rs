//! `lcx bench`'s topology figures: per condition and policy, the complex's
//! b1 against the holes the obstacles make, from each run's `summary.json`
//! (world and settled points) and `curve.csv` (b1 per observation).
//!
//! Writes `topology.csv` and `<condition>-topology.png`, and returns the
//! markdown section for `summary.md`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;

use crate::plot::{COLOURS, draw_band, draw_legend, legend_line};
use crate::stats::mean_ci;
use lcx_proto::run_report::RunTopology;

/// One finished run: its topology summary and its b1 per observation.
pub struct TopologyRun {
    pub topology: RunTopology,
    pub b1: Vec<f64>,
}

/// The runs of one policy in one condition.
pub struct PolicyRuns<'a> {
    pub policy: &'a str,
    pub runs: Vec<TopologyRun>,
}

fn median(mut xs: Vec<f64>) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    xs.sort_by(f64::total_cmp);
    Some(xs[xs.len() / 2])
}

/// The section for one condition; appends its rows to `csv` (header written
/// by the caller with [`CSV_HEADER`]) and draws `<condition>-topology.png` in `out`.
pub fn condition_section(
    out: &Path,
    condition: &str,
    policies: &[PolicyRuns],
    n_obs: u64,
    csv: &mut String,
) -> anyhow::Result<String> {
    let mut md = format!(
        "\n### {condition}\n\n| policy | runs | obstacles (at wall) | holes | b1 at {n_obs} | b0 at {n_obs} | runs ending with b1 = holes | b1 = holes from (median obs.) | one piece from (median obs.) |\n|---|---|---|---|---|---|---|---|---|\n"
    );
    for p in policies {
        let runs = &p.runs;
        if runs.is_empty() {
            let _ = writeln!(md, "| {} | 0 | | | | | | | |", p.policy);
            continue;
        }
        let f =
            |g: fn(&RunTopology) -> f64| runs.iter().map(|r| g(&r.topology)).collect::<Vec<f64>>();
        let (obstacles, _) = mean_ci(&f(|t| t.world.obstacles as f64));
        let (at_wall, _) = mean_ci(&f(|t| t.world.wall_touching as f64));
        let (holes, holes_ci) = mean_ci(&f(|t| t.world.holes as f64));
        let (b1, b1_ci) = mean_ci(&f(|t| t.betti_at_target[1] as f64));
        let (b0, b0_ci) = mean_ci(&f(|t| t.betti_at_target[0] as f64));
        let matched = runs
            .iter()
            .filter(|r| r.topology.holes_match_from.is_some())
            .count();
        let match_from = median(
            runs.iter()
                .filter_map(|r| r.topology.holes_match_from.map(|o| o as f64))
                .collect(),
        );
        let connected_from = median(
            runs.iter()
                .filter_map(|r| r.topology.connected_from.map(|o| o as f64))
                .collect(),
        );
        let show = |m: Option<f64>| m.map_or_else(|| "never".to_owned(), |v| format!("{v:.0}"));
        let _ = writeln!(
            md,
            "| {} | {} | {obstacles:.1} ({at_wall:.1}) | {holes:.1} ± {holes_ci:.1} | {b1:.1} ± {b1_ci:.1} | {b0:.1} ± {b0_ci:.1} | {matched} of {} | {} | {} |",
            p.policy,
            runs.len(),
            runs.len(),
            show(match_from),
            show(connected_from),
        );
        for r in runs {
            let t = &r.topology;
            let opt = |o: Option<u64>| o.map(|v| v.to_string()).unwrap_or_default();
            let _ = writeln!(
                csv,
                "{condition},{},{},{},{},{},{},{},{}",
                p.policy,
                t.world.obstacles,
                t.world.wall_touching,
                t.world.holes,
                t.betti_at_target[0],
                t.betti_at_target[1],
                opt(t.holes_match_from),
                opt(t.connected_from)
            );
        }
    }
    let png = out.join(format!("{condition}-topology.png"));
    plot_b1(&png, condition, policies, n_obs as usize)?;
    let _ = writeln!(md, "\n![{condition} topology]({condition}-topology.png)");
    Ok(md)
}

/// Header of `topology.csv`: one row per run.
pub const CSV_HEADER: &str = "condition,policy,obstacles,wall_touching,holes,b0_at_target,b1_at_target,b1_matches_from,connected_from\n";

/// b1 vs observations per policy (mean, shaded 95% band) with the mean hole
/// count of the worlds as a dashed line.
fn plot_b1(
    path: &Path,
    condition: &str,
    policies: &[PolicyRuns],
    n_obs: usize,
) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut bands = Vec::new();
    let mut y_max: f64 = 1.0;
    let mut holes = Vec::new();
    for p in policies {
        holes.extend(p.runs.iter().map(|r| r.topology.world.holes as f64));
        let len = p
            .runs
            .iter()
            .map(|r| r.b1.len().min(n_obs))
            .min()
            .unwrap_or(0);
        let band: Vec<(f64, f64, f64)> = (0..len)
            .map(|i| {
                let (m, h) = mean_ci(&p.runs.iter().map(|r| r.b1[i]).collect::<Vec<_>>());
                y_max = y_max.max(m + h);
                (i as f64 + 1.0, m, h)
            })
            .collect();
        bands.push((p.policy, band));
    }
    let (holes_mean, _) = mean_ci(&holes);
    let holes_mean = if holes_mean.is_nan() { 0.0 } else { holes_mean };
    y_max = y_max.max(holes_mean);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{condition}: holes in the map (b1) vs in the world"),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..n_obs.max(1) as f64, 0.0..y_max * 1.1)?;
    chart
        .configure_mesh()
        .x_desc("observations received by the server")
        .y_desc("b1")
        .draw()?;
    for (pi, (policy, band)) in bands.into_iter().enumerate() {
        draw_band(&mut chart, &band, COLOURS[pi % COLOURS.len()], policy)?;
    }
    chart
        .draw_series(DashedLineSeries::new(
            [(1.0, holes_mean), (n_obs as f64, holes_mean)],
            8,
            6,
            BLACK.stroke_width(2),
        ))?
        .label(format!("holes in the worlds (mean {holes_mean:.1})"))
        .legend(legend_line(BLACK));
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
