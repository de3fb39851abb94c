//! A sweep's aggregate: every finished run's curve read back, then
//! `summary.md` (the tables at N, the budget tables, the topology
//! section), `aggregate.csv`, `topology.csv`, `command.txt` and the plots.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use lcx_proto::server_api::Curve;

use super::{
    BenchSettings, Condition, Plan, PolicyChoice, Sweep, budget, finished_report, plots, run_dir,
    topology,
};
use crate::stats::mean_ci;

/// Per (condition, policy) label: the finished runs' curves, in seed order.
pub type Curves = BTreeMap<(String, String), Vec<Curve>>;

/// The `k`-simplices of each run at observation `n` (at its last one when
/// it has fewer).
pub fn at_budget(runs: &[Curve], n: usize, k: usize) -> Vec<f64> {
    runs.iter()
        .filter(|r| !r.counts.is_empty())
        .map(|r| r.counts_at(n as u64)[k] as f64)
        .collect()
}

/// Reads a run folder's `curve.csv`.
pub fn read_curve(dir: &Path) -> anyhow::Result<Curve> {
    let path = dir.join("curve.csv");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("no curve in {}", dir.display()))?;
    Curve::from_csv(&text).with_context(|| format!("cannot read {}", path.display()))
}

impl Sweep {
    /// The name in tables and `aggregate.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Sweep::Occupancy => "occupancy",
            Sweep::Destruction => "destruction",
            Sweep::Both => "both",
            Sweep::Range => "range",
        }
    }
}

/// Writes every output of the sweep from the finished runs in its folder.
pub fn aggregate(settings: &BenchSettings, plan: &Plan) -> anyhow::Result<()> {
    let mut curves: Curves = BTreeMap::new();
    for c in &plan.conditions {
        for p in &plan.policies {
            let mut runs = Vec::new();
            for seed in 1..=plan.seeds {
                let dir = run_dir(&settings.out, &c.label, p.label(), seed);
                if finished_report(&dir).is_some() {
                    runs.push(read_curve(&dir)?);
                }
            }
            curves.insert(key(c, p), runs);
        }
    }
    let mut md = format!(
        "# Sweep results\n\nSimplices in the server's complex at {} observations, mean ± 95% CI over seeds \
         (Student's t), 4 agents, lockstep, drive `{}`, encoder `{}`. Produced by `lcx bench{}` \
         (command line in `command.txt`).\n",
        settings.observations,
        settings.preset.drive,
        settings.preset.encoder,
        if settings.quick { " --quick" } else { "" }
    );
    for sweep in [Sweep::Occupancy, Sweep::Destruction] {
        let cs: Vec<&Condition> = plan
            .conditions
            .iter()
            .filter(|c| c.sweep == sweep)
            .collect();
        if !cs.is_empty() {
            sweep_section(settings, sweep, &cs, &plan.policies, &curves, &mut md)?;
        }
    }
    for c in &plan.conditions {
        let png = settings.out.join(format!("{}-curves.png", c.label));
        plots::plot_curves(
            &png,
            c,
            &plan.policies,
            &curves,
            settings.observations as usize,
        )?;
    }
    let mut csv = String::from(budget::CSV_HEADER);
    budget_sections(settings, plan, &curves, &mut md, &mut csv)?;
    topology_sections(settings, plan, &curves, &mut md)?;
    std::fs::write(settings.out.join("aggregate.csv"), csv)?;
    std::fs::write(settings.out.join("summary.md"), md)?;
    let command: Vec<String> = std::env::args().collect();
    std::fs::write(settings.out.join("command.txt"), command.join(" ") + "\n")?;
    Ok(())
}

fn key(c: &Condition, p: &PolicyChoice) -> (String, String) {
    (c.label.clone(), p.label().to_owned())
}

/// One sweep's table at N (every policy's counts, then every learned
/// policy over LCCA) and its plot.
fn sweep_section(
    settings: &BenchSettings,
    sweep: Sweep,
    cs: &[&Condition],
    pols: &[PolicyChoice],
    curves: &Curves,
    md: &mut String,
) -> anyhow::Result<()> {
    let n_obs = settings.observations as usize;
    let xname = if sweep == Sweep::Occupancy {
        "obstacle occupancy %"
    } else {
        "destruction probability p_l (10 obstacles)"
    };
    let _ = writeln!(md, "\n## {} sweep ({xname})\n", sweep.name());
    let mut header = String::from("| condition |");
    let mut rule = String::from("|---|");
    for p in pols {
        let _ = write!(header, " {} c0 | c1 | c2 |", p.label());
        rule.push_str("---|---|---|");
    }
    // ratios to LCCA for every learned policy (models/policy.onnx and ONNX files)
    let learned: Vec<&str> = if pols.contains(&PolicyChoice::Lcca) {
        pols.iter()
            .filter(|p| matches!(p, PolicyChoice::Onnx { .. }))
            .map(PolicyChoice::label)
            .collect()
    } else {
        Vec::new()
    };
    for l in &learned {
        let _ = write!(header, " {l}/LCCA c0 | c1 | c2 |");
        rule.push_str("---|---|---|");
    }
    let _ = writeln!(md, "{header}\n{rule}");
    for c in cs {
        let _ = writeln!(md, "{}", condition_row(c, pols, &learned, curves, n_obs));
    }
    let png = settings
        .out
        .join(format!("{}-at-{}.png", sweep.name(), settings.observations));
    plots::plot_at(&png, cs, pols, curves, n_obs, xname)?;
    let _ = writeln!(
        md,
        "\n![{}]({})",
        sweep.name(),
        png.file_name().and_then(|s| s.to_str()).unwrap_or_default()
    );
    Ok(())
}

/// One condition's row of the table at N.
fn condition_row(
    c: &Condition,
    pols: &[PolicyChoice],
    learned: &[&str],
    curves: &Curves,
    n_obs: usize,
) -> String {
    let mut row = format!("| {} |", c.label);
    let mut means: BTreeMap<&str, [f64; 3]> = BTreeMap::new();
    for p in pols {
        let runs = &curves[&key(c, p)];
        let mut m3 = [0.0; 3];
        for (k, mk) in m3.iter_mut().enumerate() {
            let (m, h) = mean_ci(&at_budget(runs, n_obs, k));
            *mk = m;
            let _ = write!(row, " {m:.0} ± {h:.0} |");
        }
        let short = runs.iter().filter(|r| r.counts.len() < n_obs).count();
        if short > 0 {
            // Mark the policy's last cell: some runs ended before N observations.
            row.truncate(row.len() - 2);
            let _ = write!(row, " ({short} short) |");
        }
        means.insert(p.label(), m3);
    }
    for l in learned {
        for (learned_k, lcca_k) in means[l].iter().zip(&means["lcca"]) {
            let _ = write!(row, " {:.2} |", learned_k / lcca_k);
        }
    }
    row
}

/// The budget section of summary.md (a table per condition, the plot
/// against ticks) and the rows of `aggregate.csv`.
fn budget_sections(
    settings: &BenchSettings,
    plan: &Plan,
    curves: &Curves,
    md: &mut String,
    csv: &mut String,
) -> anyhow::Result<()> {
    let budgets = budget::budgets(&settings.budgets, settings.observations);
    let _ = writeln!(
        md,
        "\n## Budget curves\n\n\
         Per condition and policy, at each observation budget: the simplices (c0, c1, c2), \
         the sim tick the budget's observation was made at, and the mean c0 over observations \
         1..N (the area under the c0 curve divided by N); mean ± 95% CI over seeds. Then each \
         learned or baseline policy over LCCA. A run that ended before a budget counts at its \
         last observation and at the tick cap ({} ticks, marked ≥; the number of such runs is \
         in the policy's cell). Each condition's `-curves.png` shows the counts against \
         observations and `-curves-ticks.png` against ticks.",
        settings.max_ticks
    );
    for c in &plan.conditions {
        let rows: Vec<budget::PolicyRow> = plan
            .policies
            .iter()
            .map(|p| {
                let runs = &curves[&key(c, p)];
                budget::PolicyRow {
                    policy: p.label(),
                    runs: runs.len(),
                    at: budget::measure(runs, &budgets, settings.max_ticks),
                }
            })
            .collect();
        let lead = format!("{},{},{}", c.sweep.name(), c.label, c.x);
        let (table, lines) = budget::condition_table(&c.label, &lead, &rows);
        md.push_str(&table);
        csv.push_str(&lines);
        let png = format!("{}-curves-ticks.png", c.label);
        let series: Vec<(&str, &[Curve])> = plan
            .policies
            .iter()
            .map(|p| (p.label(), curves[&key(c, p)].as_slice()))
            .collect();
        budget::plot_vs_ticks(&settings.out.join(&png), &c.label, &series)?;
        let _ = writeln!(md, "\n![{} against ticks]({png})", c.label);
    }
    Ok(())
}

/// The topology section of summary.md (b1 against the world's holes),
/// `topology.csv` and a `<condition>-topology.png` per condition. `curves`
/// are the finished runs' curves as [`aggregate`] read them, in seed order.
fn topology_sections(
    settings: &BenchSettings,
    plan: &Plan,
    curves: &Curves,
    md: &mut String,
) -> anyhow::Result<()> {
    let mut csv = String::from(topology::CSV_HEADER);
    let _ = writeln!(
        md,
        "\n## Topology: holes in the map (b1) against holes in the world\n\n\
         Holes in the world: pieces of touching obstacles that do not touch the outer wall \
         (docs/design.md#14-topology-of-the-map). b1 = holes from: the observation from which b1 \
         equals the world's holes to the end of the run, median over the runs that end so; one piece \
         from: the same for b0 = 1. Means ± 95% CI over seeds.\n"
    );
    for c in &plan.conditions {
        let mut per_policy = Vec::new();
        for p in &plan.policies {
            let mut runs = Vec::new();
            let mut finished_curves = curves[&key(c, p)].iter();
            for seed in 1..=plan.seeds {
                let dir = run_dir(&settings.out, &c.label, p.label(), seed);
                let Some(report) = finished_report(&dir) else {
                    continue;
                };
                let curve = finished_curves
                    .next()
                    .context("a run finished after its curve was read")?;
                let Some(topology) = report.topology else {
                    continue;
                };
                let b1 = (0..curve.counts.len())
                    .map(|i| curve.b1.get(i).map_or(f64::NAN, |&b| b as f64))
                    .collect();
                runs.push(topology::TopologyRun { topology, b1 });
            }
            per_policy.push(topology::PolicyRuns {
                policy: p.label(),
                runs,
            });
        }
        md.push_str(&topology::condition_section(
            &settings.out,
            &c.label,
            &per_policy,
            settings.observations,
            &mut csv,
        )?);
    }
    std::fs::write(settings.out.join("topology.csv"), csv)?;
    Ok(())
}
