//! The budget curves of `lcx bench`: per condition and policy, the simplices
//! at each observation budget (mean and 95% CI over seeds), the tick each
//! budget was reached at, the mean 0-simplex count over the observations up
//! to it (the area under the c0 curve divided by the budget), the ratios to
//! LCCA, and the counts against ticks as a plot.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;

use lcx_proto::server_api::Curve;

use crate::plot::{COLOURS, draw_band, draw_legend};
use crate::stats::mean_ci;

/// Simplices of dimension `k` after observation `i + 1`.
fn count(curve: &Curve, i: usize, k: usize) -> f64 {
    curve.counts[i][k] as f64
}

/// The tick of observation `i + 1` (NaN where its agent did not say).
fn tick(curve: &Curve, i: usize) -> f64 {
    curve
        .ticks
        .get(i)
        .copied()
        .flatten()
        .map_or(f64::NAN, |t| t as f64)
}

/// Observation requests received by observation `i + 1` (NaN when unknown).
fn requests(curve: &Curve, i: usize) -> f64 {
    curve.requests.get(i).map_or(f64::NAN, |&r| r as f64)
}

/// The budgets `lcx bench --budgets` asks for that lie below `n`, then `n`.
pub fn budgets(requested: &[u64], n: u64) -> Vec<u64> {
    let mut out: Vec<u64> = requested
        .iter()
        .copied()
        .filter(|&b| b > 0 && b < n)
        .collect();
    out.sort_unstable();
    out.dedup();
    out.push(n);
    out
}

/// A mean and the half-width of its 95% CI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    pub mean: f64,
    pub ci95: f64,
}

impl Estimate {
    fn of(values: &[f64]) -> Self {
        let (mean, ci95) = mean_ci(values);
        Self { mean, ci95 }
    }
}

/// One policy's runs measured at one budget.
#[derive(Clone, Debug, PartialEq)]
pub struct AtBudget {
    pub budget: u64,
    /// c0, c1, c2 at the budget (a run short of it: at its last observation).
    pub counts: [Estimate; 3],
    /// The tick the budget's observation was made at (a run short of it:
    /// the tick cap, a lower bound).
    pub ticks: Estimate,
    /// Mean c0 over observations 1..=budget (a short run holds its last value).
    pub c0_auc: Estimate,
    /// Observation requests the server had received by the budget's
    /// observation (a short run: by its last one).
    pub requests: Estimate,
    /// Runs that ended before the budget.
    pub short: usize,
}

/// `runs` (the curves of one condition and policy) at every budget.
pub fn measure(runs: &[Curve], budgets: &[u64], tick_cap: u64) -> Vec<AtBudget> {
    budgets
        .iter()
        .map(|&budget| measure_one(runs, budget, tick_cap))
        .collect()
}

fn measure_one(runs: &[Curve], budget: u64, tick_cap: u64) -> AtBudget {
    let b = budget as usize;
    let mut counts = [Vec::new(), Vec::new(), Vec::new()];
    let (mut ticks, mut auc, mut reqs, mut short) = (Vec::new(), Vec::new(), Vec::new(), 0);
    for run in runs.iter().filter(|r| !r.counts.is_empty()) {
        let len = run.counts.len();
        let reached = len >= b;
        let i = if reached { b - 1 } else { len - 1 };
        for (k, c) in counts.iter_mut().enumerate() {
            c.push(count(run, i, k));
        }
        reqs.push(requests(run, i));
        if reached {
            ticks.push(tick(run, i));
        } else {
            short += 1;
            ticks.push(tick_cap as f64);
        }
        let seen = len.min(b);
        let held = count(run, i, 0) * (b - seen) as f64;
        let area: f64 = (0..seen).map(|j| count(run, j, 0)).sum();
        auc.push((area + held) / b as f64);
    }
    AtBudget {
        budget,
        counts: counts.map(|c| Estimate::of(&c)),
        ticks: Estimate::of(&ticks),
        c0_auc: Estimate::of(&auc),
        requests: Estimate::of(&reqs),
        short,
    }
}

/// The `aggregate.csv` header.
pub const CSV_HEADER: &str = "sweep,condition,x,policy,runs,budget,c0_mean,c0_ci95,c1_mean,c1_ci95,c2_mean,c2_ci95,ticks_mean,ticks_ci95,c0_auc_mean,c0_auc_ci95,c0_vs_lcca,c1_vs_lcca,c2_vs_lcca,ticks_vs_lcca,c0_auc_vs_lcca,requests_mean,requests_per_simplex,short_runs\n";

/// One policy of one condition, measured, for the table and the CSV.
pub struct PolicyRow<'a> {
    pub policy: &'a str,
    pub runs: usize,
    pub at: Vec<AtBudget>,
}

/// A line of a policy's block in the table: its name and what it shows.
type Line = (&'static str, fn(&AtBudget) -> Estimate);

const LINES: [Line; 5] = [
    ("c0", |a| a.counts[0]),
    ("c1", |a| a.counts[1]),
    ("c2", |a| a.counts[2]),
    ("ticks", |a| a.ticks),
    ("c0 AUC/N", |a| a.c0_auc),
];

/// `policy / lcca` of two estimates' means.
fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 { a / b } else { f64::NAN }
}

fn cell(e: &Estimate, short: usize) -> String {
    if e.mean.is_nan() {
        return "–".into();
    }
    let mark = if short > 0 { "≥" } else { "" };
    format!("{mark}{:.0} ± {:.0}", e.mean, e.ci95)
}

fn cell_ratio(r: f64) -> String {
    if r.is_nan() {
        "–".into()
    } else {
        format!("{r:.2}")
    }
}

/// The condition's budget table (markdown) and its `aggregate.csv` rows.
/// `lead` is the CSV's `sweep,condition,x` prefix.
pub fn condition_table(label: &str, lead: &str, rows: &[PolicyRow]) -> (String, String) {
    let mut md = format!("\n### {label}\n\n");
    let mut csv = String::new();
    let Some(first) = rows.first() else {
        return (md, csv);
    };
    let mut head = String::from("| policy | |");
    let mut rule = String::from("|---|---|");
    for a in &first.at {
        let _ = write!(head, " @{} |", a.budget);
        rule.push_str("---|");
    }
    let _ = writeln!(md, "{head}\n{rule}");
    let lcca = rows.iter().find(|r| r.policy == "lcca");
    for r in rows {
        let shorts: Vec<usize> = r.at.iter().map(|a| a.short).collect();
        let short_total = shorts.iter().max().copied().unwrap_or(0);
        let name = if short_total > 0 {
            format!("{} ({} runs, {short_total} short)", r.policy, r.runs)
        } else {
            format!("{} ({} runs)", r.policy, r.runs)
        };
        for (i, (what, of)) in LINES.iter().enumerate() {
            let who = if i == 0 { name.as_str() } else { "" };
            let cells: Vec<String> =
                r.at.iter()
                    .map(|a| cell(&of(a), if *what == "ticks" { a.short } else { 0 }))
                    .collect();
            let _ = writeln!(md, "| {who} | {what} | {} |", cells.join(" | "));
        }
        csv_rows(lead, r, lcca, &mut csv);
    }
    if let Some(l) = lcca {
        for r in rows.iter().filter(|r| r.policy != "lcca") {
            for (i, (what, of)) in LINES.iter().enumerate() {
                let who = if i == 0 {
                    format!("{} / lcca", r.policy)
                } else {
                    String::new()
                };
                let cells: Vec<String> =
                    r.at.iter()
                        .zip(&l.at)
                        .map(|(a, b)| cell_ratio(ratio(of(a).mean, of(b).mean)))
                        .collect();
                let _ = writeln!(md, "| {who} | {what} | {} |", cells.join(" | "));
            }
        }
    }
    (md, csv)
}

/// A policy's `aggregate.csv` rows, one per budget, with its ratios to
/// `lcca` (NaN without it).
fn csv_rows(lead: &str, r: &PolicyRow, lcca: Option<&PolicyRow>, csv: &mut String) {
    for (k, a) in r.at.iter().enumerate() {
        let vs = |f: fn(&AtBudget) -> f64| {
            lcca.and_then(|l| l.at.get(k))
                .map_or(f64::NAN, |l| ratio(f(a), f(l)))
        };
        let found: f64 = a.counts.iter().map(|c| c.mean).sum();
        let req = a.requests.mean;
        let _ = writeln!(
            csv,
            "{lead},{},{},{},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.2},{:.2},{:.4},{:.4},{:.4},{:.4},{:.4},{:.1},{:.4},{}",
            r.policy,
            r.runs,
            a.budget,
            a.counts[0].mean,
            a.counts[0].ci95,
            a.counts[1].mean,
            a.counts[1].ci95,
            a.counts[2].mean,
            a.counts[2].ci95,
            a.ticks.mean,
            a.ticks.ci95,
            a.c0_auc.mean,
            a.c0_auc.ci95,
            vs(|a| a.counts[0].mean),
            vs(|a| a.counts[1].mean),
            vs(|a| a.counts[2].mean),
            vs(|a| a.ticks.mean),
            vs(|a| a.c0_auc.mean),
            req,
            if found > 0.0 { req / found } else { f64::NAN },
            a.short
        );
    }
}

/// The mean and 95% CI of `k`-simplices at each point of `grid` (log10
/// ticks) up to `end`: each run counts as its last observation at or before
/// that tick.
fn band_vs_ticks(runs: &[Curve], grid: &[f64], end: f64, k: usize) -> Vec<(f64, f64, f64)> {
    let runs: Vec<(&Curve, Vec<f64>)> = runs
        .iter()
        .filter(|r| !r.counts.is_empty())
        .map(|r| (r, (0..r.counts.len()).map(|i| tick(r, i)).collect()))
        .collect();
    let mut band = Vec::new();
    for &x in grid.iter().filter(|&&x| x <= end) {
        let t = 10f64.powf(x);
        let vals: Vec<f64> = runs
            .iter()
            .map(|(r, ticks)| {
                let n = ticks.partition_point(|&tk| tk <= t || tk.is_nan());
                if n == 0 { 0.0 } else { count(r, n - 1, k) }
            })
            .collect();
        let (m, h) = mean_ci(&vals);
        if m.is_finite() {
            band.push((x, m, h));
        }
    }
    band
}

/// Counts against ticks for one condition: one panel per dimension, a mean
/// line and its 95% band per policy, ticks on a log axis (the policies'
/// times differ a hundredfold). A run counts as the curve of its last
/// observation at or before each tick, and holds its value at the budget
/// after it.
pub fn plot_vs_ticks(
    path: &Path,
    label: &str,
    policies: &[(&str, &[Curve])],
) -> anyhow::Result<()> {
    let runs_ticks = |runs: &[Curve]| -> f64 {
        runs.iter()
            .filter_map(|r| r.counts.len().checked_sub(1).map(|i| tick(r, i)))
            .filter(|t| t.is_finite())
            .fold(1.0, f64::max)
    };
    let t_max = policies
        .iter()
        .map(|(_, runs)| runs_ticks(runs))
        .fold(10.0, f64::max);
    let (lo, hi) = (0.0, t_max.log10() * 1.02);
    let grid: Vec<f64> = (0..=240)
        .map(|i| lo + (hi - lo) * i as f64 / 240.0)
        .collect();
    let root = BitMapBackend::new(path, (1500, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 3));
    for (k, panel) in panels.iter().enumerate() {
        let mut bands = Vec::new();
        let mut y_max: f64 = 1.0;
        for (pi, (policy, runs)) in policies.iter().enumerate() {
            let end = runs_ticks(runs).log10();
            let band = band_vs_ticks(runs, &grid, end, k);
            for &(_, m, h) in &band {
                y_max = y_max.max(m + h);
            }
            bands.push((pi, *policy, band));
        }
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{label}: {k}-simplices vs ticks"),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(lo..hi, 0.0..y_max * 1.05)?;
        chart
            .configure_mesh()
            .x_desc("sim ticks (log scale)")
            .x_label_formatter(&|x| format!("{:.0}", 10f64.powf(*x)))
            .draw()?;
        for (pi, policy, band) in bands {
            if !band.is_empty() {
                draw_band(&mut chart, &band, COLOURS[pi % COLOURS.len()], policy)?;
            }
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(c0: &[u64], ticks: &[u64]) -> Curve {
        Curve {
            observations: c0.len() as u64,
            counts: c0.iter().map(|&c| [c, c * 2, c * 3]).collect(),
            requests: vec![1; c0.len()],
            bytes: vec![1; c0.len()],
            b0: vec![1; c0.len()],
            b1: vec![0; c0.len()],
            ticks: ticks.iter().map(|&t| Some(t)).collect(),
        }
    }

    #[test]
    fn budgets_keep_the_ones_below_the_target_then_the_target() {
        assert_eq!(
            budgets(&[100, 250, 500, 1000, 1500], 1500),
            [100, 250, 500, 1000, 1500]
        );
        assert_eq!(budgets(&[100, 250, 500], 300), [100, 250, 300]);
        assert_eq!(budgets(&[100, 250], 40), [40]);
    }

    #[test]
    fn a_short_run_counts_at_its_end_and_at_the_tick_cap() {
        let full = run(&[1, 2, 3, 4], &[5, 6, 9, 12]);
        let short = run(&[2, 2], &[3, 7]);
        let at = measure(&[full, short], &[2, 4], 100);
        assert_eq!(at[0].short, 0);
        assert_eq!(at[0].counts[0].mean, 2.0);
        assert_eq!(at[0].ticks.mean, 6.5);
        assert_eq!(at[0].c0_auc.mean, (1.5 + 2.0) / 2.0);
        assert_eq!(at[1].short, 1);
        assert_eq!(at[1].counts[1].mean, (8.0 + 4.0) / 2.0);
        assert_eq!(at[1].ticks.mean, (12.0 + 100.0) / 2.0);
        // the short run holds its last value: (2 + 2 + 2 + 2) / 4
        assert_eq!(at[1].c0_auc.mean, (2.5 + 2.0) / 2.0);
    }

    #[test]
    fn the_table_has_every_budget_and_the_ratios_to_lcca() {
        let a = run(&[2, 4], &[1, 2]);
        let b = run(&[1, 2], &[2, 8]);
        let rows = vec![
            PolicyRow {
                policy: "learned",
                runs: 1,
                at: measure(&[a], &[1, 2], 10),
            },
            PolicyRow {
                policy: "lcca",
                runs: 1,
                at: measure(&[b], &[1, 2], 10),
            },
        ];
        let (md, csv) = condition_table("occ-0", "occupancy,occ-0,0", &rows);
        assert!(md.contains("| policy | | @1 | @2 |"), "{md}");
        assert!(md.contains("| learned / lcca | c0 | 2.00 | 2.00 |"), "{md}");
        assert!(md.contains("|  | ticks | 0.50 | 0.25 |"), "{md}");
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 4, "{csv}");
        assert_eq!(CSV_HEADER.split(',').count(), lines[0].split(',').count());
        assert!(
            lines[1].starts_with("occupancy,occ-0,0,learned,1,2,4.0,"),
            "{csv}"
        );
    }
}
