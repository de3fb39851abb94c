//! What a run's map says about the world's shape: the complex's b0 and b1
//! over the run, next to the holes the obstacles make (ground truth from the
//! sim), and the plot of both.

use std::path::Path;

use anyhow::Context;
use lcx_proto::holes::ObstacleTopology;
use lcx_proto::run_report::RunTopology;
use lcx_proto::server_api::Curve;
use plotters::prelude::*;

use crate::plot::{draw_legend, legend_line};

/// The topology figures of a curve with b0/b1 columns, `None` when the
/// server kept no Betti numbers.
pub fn run_topology(curve: &Curve, target: u64, world: ObstacleTopology) -> Option<RunTopology> {
    let n = curve.b0.len().min(curve.b1.len());
    if n == 0 || n != curve.counts.len() {
        return None;
    }
    let at = |i: usize| [curve.b0[i], curve.b1[i]];
    let target_index = (target.saturating_sub(1) as usize).min(n - 1);
    Some(RunTopology {
        world,
        betti_at_target: at(target_index),
        betti_final: at(n - 1),
        connected_from: settled_from(&curve.b0[..n], 1),
        holes_match_from: settled_from(&curve.b1[..n], world.holes),
    })
}

/// The first observation (1-based) from which every value equals `value`.
fn settled_from(values: &[u64], value: u64) -> Option<u64> {
    let tail = values.iter().rev().take_while(|&&v| v == value).count();
    (tail > 0).then(|| (values.len() - tail + 1) as u64)
}

/// b0 and b1 of the complex against observations, with the world's hole
/// count as a dashed line.
pub fn topology_png(curve: &Curve, holes: u64, title: &str, path: &Path) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let n = curve.b0.len().min(curve.b1.len());
    let x_max = n.max(1) as u64;
    let y_max = curve.b0[..n]
        .iter()
        .chain(&curve.b1[..n])
        .copied()
        .chain([holes])
        .max()
        .unwrap_or(1)
        .max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(0u64..x_max, 0u64..(y_max + y_max / 10 + 1))?;
    chart
        .configure_mesh()
        .x_desc("observations received by the server")
        .y_desc("Betti number")
        .draw()?;
    let series: [(&[u64], &str, RGBColor); 2] = [
        (&curve.b0[..n], "b0 (pieces)", RGBColor(31, 119, 180)),
        (
            &curve.b1[..n],
            "b1 (holes in the complex)",
            RGBColor(214, 39, 40),
        ),
    ];
    for (values, label, colour) in series {
        chart
            .draw_series(LineSeries::new(
                values.iter().enumerate().map(|(i, &v)| (i as u64 + 1, v)),
                colour.stroke_width(2),
            ))?
            .label(label)
            .legend(legend_line(colour));
    }
    chart
        .draw_series(DashedLineSeries::new(
            [(1, holes), (x_max, holes)],
            8,
            6,
            BLACK.stroke_width(2),
        ))?
        .label(format!("holes in the world ({holes})"))
        .legend(legend_line(BLACK));
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(b0: &[u64], b1: &[u64]) -> Curve {
        Curve {
            observations: b0.len() as u64,
            counts: vec![[0; 3]; b0.len()],
            requests: vec![],
            bytes: vec![],
            b0: b0.to_vec(),
            b1: b1.to_vec(),
            ticks: vec![],
        }
    }

    const WORLD: ObstacleTopology = ObstacleTopology {
        obstacles: 3,
        wall_touching: 1,
        holes: 2,
    };

    #[test]
    fn settled_points_are_where_the_values_stop_changing() {
        let c = curve(&[1, 2, 3, 1, 2, 1, 1], &[0, 0, 1, 2, 3, 2, 2]);
        let t = run_topology(&c, 5, WORLD).unwrap();
        assert_eq!(t.betti_at_target, [2, 3]);
        assert_eq!(t.betti_final, [1, 2]);
        assert_eq!(t.connected_from, Some(6));
        assert_eq!(t.holes_match_from, Some(6));
    }

    #[test]
    fn a_run_that_ends_apart_or_wrong_never_settles() {
        let c = curve(&[1, 1, 2], &[2, 2, 1]);
        let t = run_topology(&c, 1500, WORLD).unwrap();
        assert_eq!(t.connected_from, None);
        assert_eq!(t.holes_match_from, None);
        assert_eq!(
            t.betti_at_target,
            [2, 1],
            "a short run reports its last point"
        );
    }

    #[test]
    fn a_curve_without_betti_columns_has_no_topology() {
        let mut c = curve(&[1], &[0]);
        c.b0.clear();
        c.b1.clear();
        assert_eq!(run_topology(&c, 1, WORLD), None);
    }
}
