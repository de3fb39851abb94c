//! `lcx bench`: experiment sweeps through the real processes, as in the
//! paper: simplices found at a fixed number of observations, per condition
//! and policy, mean and 95% CI over seeds.
//!
//! Layout of a results folder:
//! - `runs/<condition>/<policy>/seed-<s>/` one `lcx up` run each (curve.csv,
//!   curve.png, summary.json, logs); a finished run is never redone, so an
//!   interrupted sweep resumes where it stopped, and the same command on a
//!   finished folder only aggregates again;
//! - `aggregate.csv`: per condition, policy and observation budget
//!   (`--budgets`, then N): counts, ticks to the budget and mean c0 up to
//!   it, mean and CI, and each over LCCA's (see [`budget`]);
//! - `<sweep>-at-<N>.png`: counts at N observations per condition with CI bars;
//! - `<condition>-curves.png`: counts vs observations with shaded CI bands,
//!   and `<condition>-curves-ticks.png` the same against sim ticks;
//! - `summary.md`: the tables at N and the budget tables, with the ratios to
//!   LCCA of every learned policy
//!   (`learned` = models/policy.onnx, and each ONNX file given), and the
//!   topology section (b1 against the world's holes, see [`topology`]);
//! - `topology.csv`, `<condition>-topology.png`: the topology figures per run
//!   and b1 vs observations per policy.
//!
//! With `--comms radio` the sweep is a range sweep instead ([`radio`]): one
//! condition per radio range, in the same `runs/` layout, aggregated into
//! `radio-aggregate.csv`, `radio-summary.md` and the `radio-*.png` plots.

pub mod aggregate;
pub mod budget;
pub mod plots;
pub mod radio;
pub mod topology;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use lcx_common::child::{CpuList, available_cpus, job_cpus};
use lcx_proto::preset::WorldPreset;
use lcx_proto::run_report::RunReport;

use crate::report::read_report;
use crate::settings::{Obstacles, PolicyChoice, Progress, RunSettings};
use crate::up::up;

/// What a sweep is told.
#[derive(Debug, Clone)]
pub struct BenchSettings {
    /// The results folder.
    pub out: PathBuf,
    /// 2 seeds and 3 conditions: small enough for CI.
    pub quick: bool,
    /// Seeds per condition (`None`: 10, or 2 with `quick`).
    pub seeds: Option<u64>,
    pub sweep: Sweep,
    /// Only these conditions of the chosen sweeps, by label (empty: all).
    pub conditions: Vec<String>,
    /// Policy names, as [`PolicyChoice::parse`] takes them.
    pub policies: Vec<String>,
    /// Each run stops at this many observations.
    pub observations: u64,
    /// Runs at once (`None`: the CPUs this process may use).
    pub jobs: Option<usize>,
    /// Pin each concurrent run to CPUs of its own.
    pub pin: bool,
    /// Folder holding the binaries (`None`: next to `lcx`).
    pub bin_dir: Option<PathBuf>,
    /// Per-run wall-time limit, seconds.
    pub max_seconds: u64,
    /// A run also stops after this many sim decision ticks.
    pub max_ticks: u64,
    /// Observation budgets of the budget tables (`observations` is the last).
    pub budgets: Vec<u64>,
    pub preset: WorldPreset,
    /// `Some`: `--comms radio`, a range sweep (the sweep, conditions'
    /// obstacles, observations, budgets and tick cap above do not apply).
    pub radio: Option<radio::RangeSweep>,
}

/// Which conditions a sweep varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Sweep {
    /// Obstacle occupancy, no destruction.
    Occupancy,
    /// Landmark destruction probability, 10 obstacles.
    Destruction,
    /// Both.
    Both,
    /// Radio range under `--comms radio`, 22.7% occupancy ([`radio`]).
    #[value(skip)]
    Range,
}

/// One world setting of a sweep.
#[derive(Debug, Clone)]
pub struct Condition {
    pub sweep: Sweep,
    /// Folder and table label, e.g. `occ-0.227` or `pl-0.3`.
    pub label: String,
    /// The x value in plots.
    pub x: f64,
    pub obstacles: Obstacles,
    pub destroy: f64,
    /// The radio range of a range sweep's condition, metres
    /// (`f32::INFINITY`: unlimited); `None` with global comms.
    pub radio_range: Option<f32>,
}

/// The conditions of `sweep` (fewer with `quick`).
pub fn conditions(sweep: Sweep, quick: bool) -> Vec<Condition> {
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
        sweep: Sweep::Occupancy,
        label: format!("occ-{o}"),
        x: o * 100.0,
        obstacles: if o > 0.0 {
            Obstacles::Occupancy(o)
        } else {
            Obstacles::Count(0)
        },
        destroy: 0.0,
        radio_range: None,
    });
    let des = destruction.iter().map(|&p| Condition {
        sweep: Sweep::Destruction,
        label: format!("pl-{p}"),
        x: p,
        obstacles: Obstacles::Count(10),
        destroy: p,
        radio_range: None,
    });
    match sweep {
        Sweep::Both => occ.chain(des).collect(),
        Sweep::Occupancy => occ.collect(),
        Sweep::Destruction => des.collect(),
        Sweep::Range => radio::range_conditions(if quick {
            &radio::QUICK_RANGES
        } else {
            &radio::DEFAULT_RANGES
        }),
    }
}

/// The policies named, each once; `learned` is left out with a warning
/// when the shipped model does not exist.
fn policies(names: &[String]) -> anyhow::Result<Vec<PolicyChoice>> {
    let mut out = Vec::new();
    for name in names {
        match PolicyChoice::parse(name, Path::new("")) {
            Ok(p) => out.push(p),
            Err(crate::settings::PolicyError::MissingFile(path)) if name == "learned" => {
                tracing::warn!(
                    "{} does not exist: the learned policy is left out of this sweep",
                    path.display()
                );
            }
            Err(e) => return Err(e.into()),
        }
    }
    if out.is_empty() {
        bail!("no policy to run");
    }
    Ok(out)
}

/// A sweep's plan: its conditions, policies and seeds.
pub struct Plan {
    pub conditions: Vec<Condition>,
    pub policies: Vec<PolicyChoice>,
    pub seeds: u64,
}

impl Plan {
    fn of(settings: &BenchSettings) -> anyhow::Result<Self> {
        let mut conds = sweep_conditions(settings);
        if !settings.conditions.is_empty() {
            let known: Vec<String> = conds.iter().map(|c| c.label.clone()).collect();
            if let Some(unknown) = settings.conditions.iter().find(|l| !known.contains(l)) {
                bail!(
                    "unknown condition {unknown:?}: the chosen sweeps have {}",
                    known.join(", ")
                );
            }
            conds.retain(|c| settings.conditions.contains(&c.label));
        }
        let policies = policies(&settings.policies)?;
        if settings.radio.is_some() && policies.contains(&PolicyChoice::Lcca) {
            bail!("{}", crate::settings::LCCA_UNDER_RADIO);
        }
        Ok(Self {
            conditions: conds,
            policies,
            seeds: settings
                .seeds
                .unwrap_or(if settings.quick { 2 } else { 10 }),
        })
    }
}

/// The conditions `settings` ask for, before `--conditions` picks among
/// them: the range sweep's under `--comms radio`, else those of the sweep.
pub fn sweep_conditions(settings: &BenchSettings) -> Vec<Condition> {
    match &settings.radio {
        Some(sweep) => radio::range_conditions(&sweep.ranges(settings.quick)),
        None => conditions(settings.sweep, settings.quick),
    }
}

/// The file `lcx bench` prints at the end: `radio-summary.md` for a range
/// sweep, else `summary.md`.
pub fn summary_file(settings: &BenchSettings) -> &'static str {
    if settings.radio.is_some() {
        "radio-summary.md"
    } else {
        "summary.md"
    }
}

/// One run of a sweep.
struct RunSpec {
    condition: Condition,
    policy: PolicyChoice,
    seed: u64,
    dir: PathBuf,
}

impl RunSpec {
    fn name(&self) -> String {
        format!(
            "{}/{}/seed-{}",
            self.condition.label,
            self.policy.label(),
            self.seed
        )
    }

    fn settings(&self, bench: &BenchSettings, cpus: Option<CpuList>) -> RunSettings {
        let run = RunSettings {
            policy: self.policy.clone(),
            seed: self.seed,
            obstacles: self.condition.obstacles,
            destroy: self.condition.destroy,
            agents: 4,
            observations: bench.observations,
            ticks: Some(bench.max_ticks),
            // a run that stops observing ends at the tick cap and counts as
            // short: its figures stay a function of its seed
            stall_ticks: None,
            max_seconds: bench.max_seconds,
            bin_dir: bench.bin_dir.clone(),
            cpus,
            progress: Progress::Silent,
            preset: bench.preset,
            ..RunSettings::default()
        };
        match (&bench.radio, self.condition.radio_range) {
            (Some(sweep), Some(range)) => radio::run_settings(run, sweep, range),
            _ => run,
        }
    }
}

/// `out/runs/<condition>/<policy>/seed-<s>`: where one run of a sweep lives.
pub fn run_dir(out: &Path, condition: &str, policy: &str, seed: u64) -> PathBuf {
    out.join("runs")
        .join(condition)
        .join(policy)
        .join(format!("seed-{seed}"))
}

/// A finished run's report: its summary.json parses, records no failure,
/// and a curve.csv lies beside it.
pub fn finished_report(dir: &Path) -> Option<RunReport> {
    let report = read_report(dir)?;
    (report.failures.is_empty() && dir.join("curve.csv").exists()).then_some(report)
}

/// Runs the sweep and writes every output; returns the results folder.
pub async fn bench(settings: &BenchSettings) -> anyhow::Result<PathBuf> {
    let plan = Plan::of(settings)?;
    std::fs::create_dir_all(&settings.out)
        .with_context(|| format!("cannot create {}", settings.out.display()))?;
    let mut specs = Vec::new();
    for c in &plan.conditions {
        for p in &plan.policies {
            for seed in 1..=plan.seeds {
                specs.push(RunSpec {
                    condition: c.clone(),
                    policy: p.clone(),
                    seed,
                    dir: run_dir(&settings.out, &c.label, p.label(), seed),
                });
            }
        }
    }
    let todo: Vec<RunSpec> = specs
        .into_iter()
        .filter(|s| finished_report(&s.dir).is_none())
        .collect();
    let total = plan.conditions.len() * plan.policies.len() * plan.seeds as usize;
    tracing::info!(runs = total, already_done = total - todo.len(), pinned = settings.pin, out = %settings.out.display(), "sweep");
    let failures = run_all(settings, todo).await?;
    match &settings.radio {
        Some(sweep) => radio::aggregate(settings, &plan, sweep)?,
        None => aggregate::aggregate(settings, &plan)?,
    }
    if !failures.is_empty() {
        bail!(
            "{} run(s) failed (rerun the same command to retry them): {}",
            failures.len(),
            failures.join(", ")
        );
    }
    Ok(settings.out.clone())
}

/// Runs `todo`, as many at once as there are job slots, each slot on CPUs
/// of its own unless pinning is off; returns the names of the failed runs.
async fn run_all(settings: &BenchSettings, todo: Vec<RunSpec>) -> anyhow::Result<Vec<String>> {
    let cpus = available_cpus();
    let jobs = settings.jobs.unwrap_or(cpus.len()).max(1);
    // CPUs of each job slot; a run takes a free slot and gives it back when done
    let slot_cpus: Vec<Option<CpuList>> = if settings.pin {
        job_cpus(&cpus, jobs)
            .into_iter()
            .map(|c| (!c.is_empty()).then_some(CpuList(c)))
            .collect()
    } else {
        vec![None; jobs]
    };
    let mut free_slots: Vec<usize> = (0..jobs).rev().collect();
    let bar = sweep_bar(todo.len() as u64);
    let started = Instant::now();
    let mut failures = Vec::new();
    let mut queue = todo.into_iter();
    let mut running = tokio::task::JoinSet::new();
    loop {
        while let Some(&slot) = free_slots.last() {
            let Some(spec) = queue.next() else { break };
            free_slots.pop();
            let run_settings = spec.settings(settings, slot_cpus[slot].clone());
            let name = spec.name();
            running.spawn(async move { (name, slot, up(&run_settings, &spec.dir).await) });
        }
        let Some(done) = running.join_next().await else {
            break;
        };
        let (name, slot, result) = done.context("a run task panicked")?;
        free_slots.push(slot);
        match result {
            Ok(r) if settings.radio.is_some() => bar.set_message(format!(
                "{name}: base c0 {} at tick {}",
                r.counts_final[0], r.ticks
            )),
            Ok(r) => bar.set_message(format!(
                "{name}: c0 {} at {}",
                r.counts_at_target[0], settings.observations
            )),
            Err(e) => {
                bar.println(format!("run {name} failed: {e:#}"));
                failures.push(name.clone());
            }
        }
        bar.inc(1);
        log_progress(&bar, &name, started);
    }
    bar.finish_and_clear();
    tracing::info!(
        elapsed_s = started.elapsed().as_secs(),
        failed = failures.len(),
        "runs finished"
    );
    Ok(failures)
}

fn sweep_bar(runs: u64) -> ProgressBar {
    let bar = ProgressBar::new(runs);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:32}] {pos}/{len} runs, ETA {eta}  {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar
}

/// With no terminal (a log file, CI): a log line per run instead of the bar.
fn log_progress(bar: &ProgressBar, name: &str, started: Instant) {
    if !bar.is_hidden() {
        return;
    }
    let (done, all) = (bar.position(), bar.length().unwrap_or(0));
    let per_run = started.elapsed().as_secs_f64() / done.max(1) as f64;
    let eta_s = (per_run * (all - done) as f64).round() as u64;
    tracing::info!(run = %name, done, of = all, elapsed_s = started.elapsed().as_secs(), eta_s, "run finished");
}
