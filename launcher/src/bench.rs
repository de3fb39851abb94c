//! `lcx bench`: experiment sweeps through the real processes, as in the
//! paper: simplices found at a fixed number of observations, per condition
//! and policy, mean and 95% CI over seeds.
//!
//! Layout of a results folder:
//! - `runs/<condition>/<policy>/seed-<s>/` one `lcx up` run each (curve.csv,
//!   curve.png, summary.json, logs); a finished run is never redone, so an
//!   interrupted sweep resumes where it stopped;
//! - `aggregate.csv`: per condition, policy and observation budget
//!   (`--budgets`, then N): counts, ticks to the budget and mean c0 up to
//!   it, mean and CI, and each over LCCA's (see [`crate::bench_budget`]);
//! - `<sweep>-at-<N>.png`: counts at N observations per condition with CI bars;
//! - `<condition>-curves.png`: counts vs observations with shaded CI bands,
//!   and `<condition>-curves-ticks.png` the same against sim ticks;
//! - `summary.md`: the tables at N and the budget tables, with the ratios to
//!   LCCA of every learned policy
//!   (`learned` = models/policy.onnx, and each ONNX file given), and the
//!   topology section (b1 against the world's holes, see [`crate::bench_topology`]);
//! - `topology.csv`, `<condition>-topology.png`: the topology figures per run
//!   and b1 vs observations per policy.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use lcx_common::child::{CpuList, available_cpus, job_cpus};
use lcx_proto::sim_api::Clock;
use plotters::prelude::*;

use crate::bench_budget::{self, CurveRow};
use crate::bench_topology;
use crate::command_lines::WorldPreset;
use crate::plot::{COLOURS, draw_band, draw_legend, legend_line};
use crate::stats::mean_ci;
use crate::up::{RunReport, Transport, UpArgs, up};

/// Flags of `lcx bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Results folder.
    #[arg(long, default_value = "results/sweep")]
    pub out: PathBuf,
    /// 2 seeds, 3 conditions: small enough for CI.
    #[arg(long)]
    pub quick: bool,
    /// Seeds per condition (default 10, or 2 with --quick).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// Which sweeps: occupancy, destruction or both.
    #[arg(long, default_value = "both")]
    pub sweep: String,
    /// Only these conditions of the chosen sweeps, by label, comma separated
    /// (e.g. `occ-0.227,pl-0`; default: all of them).
    #[arg(long, value_delimiter = ',')]
    pub conditions: Vec<String>,
    /// Policies, comma separated: learned (models/policy.onnx), lcca, greedy,
    /// or paths of ONNX files.
    #[arg(long, value_delimiter = ',', default_value = "learned,lcca,greedy")]
    pub policies: Vec<String>,
    /// Stop each run at this many observations.
    #[arg(long, default_value_t = 1500)]
    pub observations: u64,
    /// Runs at once (default: the number of CPUs this process may use).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Let the OS move every run's processes over every CPU, instead of
    /// pinning each concurrent run to CPUs of its own (pinning is faster:
    /// a run's processes wake each other on one core and keep its caches).
    #[arg(long)]
    pub no_pin: bool,
    /// Folder holding the binaries (default: next to lcx).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Per-run wall-time limit, seconds.
    #[arg(long, default_value_t = 900)]
    pub max_seconds: u64,
    /// A run also stops after this many sim decision ticks, so a policy that
    /// rarely observes (greedy once little is left in sight) cannot run for
    /// hours; such a run is reported at its last observation and counted
    /// under `short_runs`. LCCA needs about 80,000 ticks for 1500
    /// observations; 120,000 ticks are 12,000 s (3.3 h) of robot time.
    #[arg(long, default_value_t = 120_000)]
    pub max_ticks: u64,
    /// Observation budgets of the budget tables (those below
    /// `--observations`; `--observations` itself is always the last).
    #[arg(long, value_delimiter = ',', default_value = "100,250,500,1000,1500")]
    pub budgets: Vec<u64>,
    #[command(flatten)]
    pub preset: WorldPreset,
}

/// One world setting of a sweep.
#[derive(Debug, Clone)]
struct Condition {
    sweep: &'static str,
    /// Folder and table label, e.g. `occ-0.227` or `pl-0.3`.
    label: String,
    /// The x value in plots.
    x: f64,
    obstacles: u32,
    occupancy: Option<f64>,
    destroy: f64,
}

fn conditions(sweep: &str, quick: bool) -> anyhow::Result<Vec<Condition>> {
    let occupancy: &[f64] = if quick {
        &[0.0, 0.227]
    } else {
        &[0.0, 0.05, 0.10, 0.15, 0.227, 0.30]
    };
    let destruction: &[f64] = if quick {
        &[0.2]
    } else {
        &[0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    };
    let occ = occupancy.iter().map(|&o| Condition {
        sweep: "occupancy",
        label: format!("occ-{o}"),
        x: o * 100.0,
        obstacles: 0,
        occupancy: (o > 0.0).then_some(o),
        destroy: 0.0,
    });
    let des = destruction.iter().map(|&p| Condition {
        sweep: "destruction",
        label: format!("pl-{p}"),
        x: p,
        obstacles: 10,
        occupancy: None,
        destroy: p,
    });
    Ok(match sweep {
        "both" => occ.chain(des).collect(),
        "occupancy" => occ.collect(),
        "destruction" => des.collect(),
        other => bail!("unknown sweep {other:?}: use occupancy, destruction or both"),
    })
}

/// A policy as the user named it and as `lcx-agent --policy` takes it.
#[derive(Debug, Clone)]
struct PolicyChoice {
    label: String,
    arg: String,
}

fn policies(names: &[String]) -> anyhow::Result<Vec<PolicyChoice>> {
    let mut out = Vec::new();
    for name in names {
        match name.as_str() {
            "learned" => {
                let path = Path::new("models/policy.onnx");
                if path.exists() {
                    out.push(PolicyChoice {
                        label: "learned".into(),
                        arg: path.display().to_string(),
                    });
                } else {
                    tracing::warn!(
                        "models/policy.onnx does not exist yet: the learned policy is left out of this sweep"
                    );
                }
            }
            "lcca" | "greedy" => out.push(PolicyChoice {
                label: name.clone(),
                arg: name.clone(),
            }),
            path if path.ends_with(".onnx") => {
                if !Path::new(path).exists() {
                    bail!("policy file {path} does not exist");
                }
                let label = Path::new(path)
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or("onnx")
                    .to_owned();
                out.push(PolicyChoice {
                    label,
                    arg: path.to_owned(),
                });
            }
            other => bail!("unknown policy {other:?}: use learned, lcca, greedy or an .onnx path"),
        }
    }
    if out.is_empty() {
        bail!("no policy to run");
    }
    Ok(out)
}

struct RunSpec {
    condition: Condition,
    policy: PolicyChoice,
    seed: u64,
    dir: PathBuf,
}

/// `out/runs/<condition>/<policy>/seed-<s>`: where one run of a sweep lives.
fn run_dir(out: &Path, condition: &str, policy: &str, seed: u64) -> PathBuf {
    out.join("runs")
        .join(condition)
        .join(policy)
        .join(format!("seed-{seed}"))
}

/// A finished run's report: its summary.json parses, records no failure,
/// and a curve.csv lies beside it.
fn finished_report(dir: &Path) -> Option<RunReport> {
    let text = std::fs::read_to_string(dir.join("summary.json")).ok()?;
    let report: RunReport = serde_json::from_str(&text).ok()?;
    (report.failures.is_empty() && dir.join("curve.csv").exists()).then_some(report)
}

fn finished(dir: &Path) -> bool {
    finished_report(dir).is_some()
}

/// Reads a run's `curve.csv` as [`CurveRow`]s (NaN where a curve has no
/// b0/b1 or tick columns).
fn read_curve(dir: &Path) -> anyhow::Result<Vec<CurveRow>> {
    let text = std::fs::read_to_string(dir.join("curve.csv"))
        .with_context(|| format!("no curve in {}", dir.display()))?;
    let mut rows = Vec::new();
    for line in text.lines().filter(|l| !l.starts_with('#')).skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .skip(1)
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        if v.len() >= 5 {
            let mut row = [f64::NAN; 8];
            for (cell, value) in row.iter_mut().zip(&v) {
                *cell = *value;
            }
            rows.push(row);
        }
    }
    Ok(rows)
}

/// Runs the sweep and writes every output; returns the results folder.
pub async fn bench(args: BenchArgs) -> anyhow::Result<PathBuf> {
    let mut conds = conditions(&args.sweep, args.quick)?;
    if !args.conditions.is_empty() {
        let known: Vec<String> = conds.iter().map(|c| c.label.clone()).collect();
        if let Some(unknown) = args.conditions.iter().find(|l| !known.contains(l)) {
            bail!(
                "unknown condition {unknown:?}: the chosen sweeps have {}",
                known.join(", ")
            );
        }
        conds.retain(|c| args.conditions.contains(&c.label));
    }
    let pols = policies(&args.policies)?;
    let seeds = args.seeds.unwrap_or(if args.quick { 2 } else { 10 });
    let cpus = available_cpus();
    let jobs = args.jobs.unwrap_or(cpus.len()).max(1);
    // CPUs of each job slot; a run takes a free slot and gives it back when done
    let slot_cpus: Vec<Option<CpuList>> = if args.no_pin {
        vec![None; jobs]
    } else {
        job_cpus(&cpus, jobs)
            .into_iter()
            .map(|c| (!c.is_empty()).then_some(CpuList(c)))
            .collect()
    };
    let mut free_slots: Vec<usize> = (0..jobs).rev().collect();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;

    let mut specs = Vec::new();
    for c in &conds {
        for p in &pols {
            for seed in 1..=seeds {
                let dir = run_dir(&args.out, &c.label, &p.label, seed);
                specs.push(RunSpec {
                    condition: c.clone(),
                    policy: p.clone(),
                    seed,
                    dir,
                });
            }
        }
    }
    let todo: Vec<&RunSpec> = specs.iter().filter(|s| !finished(&s.dir)).collect();
    let total = specs.len();
    tracing::info!(runs = total, already_done = total - todo.len(), jobs, pinned = !args.no_pin, out = %args.out.display(), "sweep");
    let bar = ProgressBar::new(todo.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:32}] {pos}/{len} runs, ETA {eta}  {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let started = Instant::now();
    let mut failures = Vec::new();
    let mut queue = todo.into_iter();
    let mut running = tokio::task::JoinSet::new();
    loop {
        while let Some(&slot) = free_slots.last() {
            let Some(spec) = queue.next() else { break };
            free_slots.pop();
            let up_args = UpArgs {
                policy: Some(spec.policy.arg.clone()),
                stochastic: false,
                no_hold: false,
                sim_transport: Transport::Unix,
                seed: spec.seed,
                obstacles: spec.condition.obstacles,
                occupancy: spec.condition.occupancy,
                destroy: spec.condition.destroy,
                agents: 4,
                clock: Clock::Lockstep,
                observations: args.observations,
                ticks: Some(args.max_ticks),
                max_seconds: args.max_seconds,
                out: Some(spec.dir.clone()),
                bin_dir: args.bin_dir.clone(),
                cpus: slot_cpus[slot].clone(),
                quiet: true,
                viewer: false,
                faults: None,
                restart_server: false,
                preset: args.preset,
                embedded: true,
            };
            let name = format!(
                "{}/{}/seed-{}",
                spec.condition.label, spec.policy.label, spec.seed
            );
            running.spawn(async move { (name, slot, up(up_args).await) });
        }
        let Some(done) = running.join_next().await else {
            break;
        };
        let (name, slot, result) = done.context("a run task panicked")?;
        free_slots.push(slot);
        match result {
            Ok(r) => bar.set_message(format!(
                "{name}: c0 {} at {}",
                r.counts_at_target[0], args.observations
            )),
            Err(e) => {
                bar.println(format!("run {name} failed: {e:#}"));
                failures.push(name.clone());
            }
        }
        bar.inc(1);
        if bar.is_hidden() {
            // no terminal (a log file, CI): a log line per run instead of the bar
            let (done, all) = (bar.position(), bar.length().unwrap_or(0));
            let per_run = started.elapsed().as_secs_f64() / done.max(1) as f64;
            let eta_s = (per_run * (all - done) as f64).round() as u64;
            tracing::info!(run = %name, done, of = all, elapsed_s = started.elapsed().as_secs(), eta_s, "run finished");
        }
    }
    bar.finish_and_clear();
    tracing::info!(
        elapsed_s = started.elapsed().as_secs(),
        failed = failures.len(),
        "runs finished"
    );

    aggregate(&args, &conds, &pols, seeds)?;
    if !failures.is_empty() {
        bail!(
            "{} run(s) failed (rerun the same command to retry them): {}",
            failures.len(),
            failures.join(", ")
        );
    }
    Ok(args.out.clone())
}

/// Per condition and policy: the runs' curves.
type Curves = BTreeMap<(String, String), Vec<Vec<CurveRow>>>;

fn aggregate(
    args: &BenchArgs,
    conds: &[Condition],
    pols: &[PolicyChoice],
    seeds: u64,
) -> anyhow::Result<()> {
    let n_obs = args.observations as usize;
    let mut curves: Curves = BTreeMap::new();
    for c in conds {
        for p in pols {
            let mut runs = Vec::new();
            for seed in 1..=seeds {
                let dir = run_dir(&args.out, &c.label, &p.label, seed);
                if finished(&dir) {
                    runs.push(read_curve(&dir)?);
                }
            }
            curves.insert((c.label.clone(), p.label.clone()), runs);
        }
    }
    // Counts at N observations (the last point if a run has fewer).
    let at = |runs: &Vec<Vec<CurveRow>>, k: usize| -> Vec<f64> {
        runs.iter()
            .filter_map(|r| {
                r.get(n_obs.saturating_sub(1))
                    .or(r.last())
                    .map(|row| row[k])
            })
            .collect()
    };
    let mut csv = String::from(bench_budget::CSV_HEADER);
    let mut md = format!(
        "# Sweep results\n\nSimplices in the server's complex at {} observations, mean ± 95% CI over seeds \
         (Student's t), 4 agents, lockstep, drive `{}`, encoder `{}`. Produced by `lcx bench{}` \
         (command line in `command.txt`).\n",
        args.observations,
        args.preset.drive,
        args.preset.encoder,
        if args.quick { " --quick" } else { "" }
    );
    for sweep in ["occupancy", "destruction"] {
        let cs: Vec<&Condition> = conds.iter().filter(|c| c.sweep == sweep).collect();
        if cs.is_empty() {
            continue;
        }
        let xname = if sweep == "occupancy" {
            "obstacle occupancy %"
        } else {
            "destruction probability p_l (10 obstacles)"
        };
        let _ = writeln!(md, "\n## {sweep} sweep ({xname})\n");
        let mut header = String::from("| condition |");
        let mut rule = String::from("|---|");
        for p in pols {
            let _ = write!(header, " {} c0 | c1 | c2 |", p.label);
            rule.push_str("---|---|---|");
        }
        // ratios to LCCA for every learned policy (models/policy.onnx and ONNX files)
        let learned: Vec<&str> = if pols.iter().any(|p| p.label == "lcca") {
            pols.iter()
                .map(|p| p.label.as_str())
                .filter(|l| *l != "lcca" && *l != "greedy")
                .collect()
        } else {
            Vec::new()
        };
        for l in &learned {
            let _ = write!(header, " {l}/LCCA c0 | c1 | c2 |");
            rule.push_str("---|---|---|");
        }
        let _ = writeln!(md, "{header}\n{rule}");
        for c in &cs {
            let mut row = format!("| {} |", c.label);
            let mut means: BTreeMap<&str, [f64; 3]> = BTreeMap::new();
            for p in pols {
                let runs = &curves[&(c.label.clone(), p.label.clone())];
                let mut m3 = [0.0; 3];
                for (k, mk) in m3.iter_mut().enumerate() {
                    let (m, h) = mean_ci(&at(runs, k));
                    *mk = m;
                    let _ = write!(row, " {m:.0} ± {h:.0} |");
                }
                let short = runs.iter().filter(|r| r.len() < n_obs).count();
                if short > 0 {
                    // Mark the policy's last cell: some runs ended before N observations.
                    row.truncate(row.len() - 2);
                    let _ = write!(row, " ({short} short) |");
                }
                means.insert(p.label.as_str(), m3);
            }
            for l in &learned {
                for (learned_k, lcca_k) in means[l].iter().zip(&means["lcca"]) {
                    let _ = write!(row, " {:.2} |", learned_k / lcca_k);
                }
            }
            let _ = writeln!(md, "{row}");
        }
        let png = args
            .out
            .join(format!("{sweep}-at-{}.png", args.observations));
        plot_at(&png, &cs, pols, &curves, n_obs, xname)?;
        let _ = writeln!(
            md,
            "\n![{sweep}]({})",
            png.file_name().and_then(|s| s.to_str()).unwrap_or_default()
        );
    }
    for c in conds {
        plot_curves(
            &args.out.join(format!("{}-curves.png", c.label)),
            c,
            pols,
            &curves,
            n_obs,
        )?;
    }
    budget_sections(args, conds, pols, &curves, &mut md, &mut csv)?;
    topology_sections(args, conds, pols, seeds, &curves, &mut md)?;
    std::fs::write(args.out.join("aggregate.csv"), csv)?;
    std::fs::write(args.out.join("summary.md"), md)?;
    let command: Vec<String> = std::env::args().collect();
    std::fs::write(args.out.join("command.txt"), command.join(" ") + "\n")?;
    Ok(())
}

/// The budget section of summary.md (a table per condition, the plot
/// against ticks) and the rows of `aggregate.csv`.
fn budget_sections(
    args: &BenchArgs,
    conds: &[Condition],
    pols: &[PolicyChoice],
    curves: &Curves,
    md: &mut String,
    csv: &mut String,
) -> anyhow::Result<()> {
    let budgets = bench_budget::budgets(&args.budgets, args.observations);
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
        args.max_ticks
    );
    for c in conds {
        let rows: Vec<bench_budget::PolicyRow> = pols
            .iter()
            .map(|p| {
                let runs = &curves[&(c.label.clone(), p.label.clone())];
                bench_budget::PolicyRow {
                    policy: &p.label,
                    runs: runs.len(),
                    at: bench_budget::measure(runs, &budgets, args.max_ticks),
                }
            })
            .collect();
        let lead = format!("{},{},{}", c.sweep, c.label, c.x);
        let (table, lines) = bench_budget::condition_table(&c.label, &lead, &rows);
        md.push_str(&table);
        csv.push_str(&lines);
        let png = format!("{}-curves-ticks.png", c.label);
        let series: Vec<(&str, &[Vec<CurveRow>])> = pols
            .iter()
            .map(|p| {
                let runs = &curves[&(c.label.clone(), p.label.clone())];
                (p.label.as_str(), runs.as_slice())
            })
            .collect();
        bench_budget::plot_vs_ticks(&args.out.join(&png), &c.label, &series)?;
        let _ = writeln!(md, "\n![{} against ticks]({png})", c.label);
    }
    Ok(())
}

/// The topology section of summary.md (b1 against the world's holes),
/// `topology.csv` and a `<condition>-topology.png` per condition. `curves`
/// are the finished runs' curves as [`aggregate`] read them, in seed order.
fn topology_sections(
    args: &BenchArgs,
    conds: &[Condition],
    pols: &[PolicyChoice],
    seeds: u64,
    curves: &Curves,
    md: &mut String,
) -> anyhow::Result<()> {
    let mut csv = String::from(bench_topology::CSV_HEADER);
    let _ = writeln!(
        md,
        "\n## Topology: holes in the map (b1) against holes in the world\n\n\
         Holes in the world: pieces of touching obstacles that do not touch the outer wall \
         (docs/design.md#14-topology-of-the-map). b1 = holes from: the observation from which b1 \
         equals the world's holes to the end of the run, median over the runs that end so; one piece \
         from: the same for b0 = 1. Means ± 95% CI over seeds.\n"
    );
    for c in conds {
        let mut per_policy = Vec::new();
        for p in pols {
            let mut runs = Vec::new();
            let mut finished_curves = curves[&(c.label.clone(), p.label.clone())].iter();
            for seed in 1..=seeds {
                let dir = run_dir(&args.out, &c.label, &p.label, seed);
                let Some(report) = finished_report(&dir) else {
                    continue;
                };
                let curve = finished_curves
                    .next()
                    .context("a run finished after its curve was read")?;
                let Some(topology) = report.topology else {
                    continue;
                };
                runs.push(bench_topology::TopologyRun {
                    topology,
                    b1: curve.iter().map(|row| row[6]).collect(),
                });
            }
            per_policy.push(bench_topology::PolicyRuns {
                policy: &p.label,
                runs,
            });
        }
        md.push_str(&bench_topology::condition_section(
            &args.out,
            &c.label,
            &per_policy,
            args.observations,
            &mut csv,
        )?);
    }
    std::fs::write(args.out.join("topology.csv"), csv)?;
    Ok(())
}

/// Counts at N per condition, one panel per dimension, CI bars per policy.
fn plot_at(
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
                let runs = &curves[&(c.label.clone(), p.label.clone())];
                let vals: Vec<f64> = runs
                    .iter()
                    .filter_map(|r| {
                        r.get(n_obs.saturating_sub(1))
                            .or(r.last())
                            .map(|row| row[k])
                    })
                    .collect();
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
                .label(p.label.clone())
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
fn plot_curves(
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
            let runs = &curves[&(c.label.clone(), p.label.clone())];
            let len = runs.iter().map(|r| r.len().min(n_obs)).min().unwrap_or(0);
            let mut band = Vec::with_capacity(len);
            for i in 0..len {
                let vals: Vec<f64> = runs.iter().map(|r| r[i][k]).collect();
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
            draw_band(&mut chart, &band, COLOURS[pi % COLOURS.len()], &p.label)?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
