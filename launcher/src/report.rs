//! A finished run's report ([`RunReport`], `summary.json`) and the files
//! beside it in the run folder: `curve.csv`, `curve.png`, `topology.png`.

use std::path::Path;
use std::time::Instant;

use lcx_proto::agent_api::RunSummary;
use lcx_proto::run_report::{RUN_REPORT_SCHEMA, RunReport, WorldFacts};
use lcx_proto::server_api::Curve;
use lcx_proto::sim_api::WorldState;

use crate::plot;
use crate::settings::{Obstacles, RunSettings};
use crate::topology;

/// What the run left behind, for its report.
pub struct Outcome<'a> {
    /// The server's whole curve (observations past the target included).
    pub curve: &'a Curve,
    /// Each agent's summary, in agent order.
    pub summaries: &'a [RunSummary],
    /// The sim's last tick seen.
    pub ticks: u64,
    pub started: Instant,
    pub failures: Vec<String>,
}

/// The report of a run with `settings` that ended as `outcome` says.
pub fn report(settings: &RunSettings, outcome: Outcome) -> RunReport {
    let Outcome {
        curve,
        summaries,
        ticks,
        started,
        failures,
    } = outcome;
    let sum = |field: fn(&RunSummary) -> u64| summaries.iter().map(field).sum::<u64>();
    RunReport {
        schema: RUN_REPORT_SCHEMA,
        policy: settings.policy.agent_arg(),
        seed: settings.seed,
        agents: settings.agents,
        preset: settings.preset,
        observations: curve.observations,
        counts_at_target: curve.counts_at(settings.observations),
        counts_final: curve.counts.last().copied().unwrap_or([0; 3]),
        wall_s: started.elapsed().as_secs_f64(),
        ticks,
        ticks_at_target: curve.tick_at(settings.observations),
        requests: sum(|s| s.metrics.requests),
        retries: sum(|s| s.metrics.retries),
        bytes_up: sum(|s| s.metrics.bytes_up),
        bytes_down: sum(|s| s.metrics.bytes_down),
        agent_summaries: summaries.to_vec(),
        topology: None,
        server_restarts: 0,
        faults: None,
        world: None,
        warnings: Vec::new(),
        failures,
        radio: None,
    }
}

/// The world as the sim really built it.
pub fn world_facts(world: &WorldState) -> WorldFacts {
    let covered: f64 = world.obstacles.iter().map(|o| f64::from(o.area())).sum();
    WorldFacts {
        obstacles: world.obstacles.len() as u64,
        occupancy: covered / f64::from(world.arena.area()).max(f64::MIN_POSITIVE),
        landmarks: world.landmarks.len() as u64,
    }
}

/// How far an occupancy may land from its target before the run says so
/// (obstacles are whole boxes: the last one lands the world near it).
const OCCUPANCY_SLACK: f64 = 0.03;

/// Where the world differs from what `settings` asked for.
pub fn world_warnings(settings: &RunSettings, facts: &WorldFacts) -> Vec<String> {
    match settings.obstacles {
        Obstacles::Count(asked) if facts.obstacles < u64::from(asked) => vec![format!(
            "the world holds {} of the {asked} obstacles asked for ({:.1}% of the arena): no more fit without overlap",
            facts.obstacles,
            100.0 * facts.occupancy
        )],
        Obstacles::Occupancy(target) if (facts.occupancy - target).abs() > OCCUPANCY_SLACK => {
            vec![format!(
                "the world's obstacles cover {:.1}% of the arena where {:.1}% was asked for ({} obstacles)",
                100.0 * facts.occupancy,
                100.0 * target,
                facts.obstacles
            )]
        }
        _ => Vec::new(),
    }
}

/// `curve.csv`, `curve.png` (a warning when it cannot be drawn),
/// `topology.png` when the report has topology figures, and `summary.json`
/// in the run folder. `curve` is the curve up to the target.
pub fn write_outputs(
    settings: &RunSettings,
    out: &Path,
    curve: &Curve,
    report: &RunReport,
) -> anyhow::Result<()> {
    std::fs::write(
        out.join("curve.csv"),
        plot::curve_csv(curve, &settings.preset),
    )?;
    let title = format!(
        "{} agents, policy {}, seed {}",
        settings.agents,
        settings.policy.short_name(),
        settings.seed
    );
    if let Err(e) = plot::curve_png(&curve.counts, &title, &out.join("curve.png")) {
        tracing::warn!(error = %e, "could not draw curve.png");
    }
    if let Some(t) = &report.topology
        && let Err(e) =
            topology::topology_png(curve, t.world.holes, &title, &out.join("topology.png"))
    {
        tracing::warn!(error = %e, "could not draw topology.png");
    }
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(report)?,
    )?;
    Ok(())
}

/// Reads a run folder's `summary.json`; `None` when it is missing, does not
/// parse, or has another schema than this build's.
pub fn read_report(dir: &Path) -> Option<RunReport> {
    let text = std::fs::read_to_string(dir.join("summary.json")).ok()?;
    let report: RunReport = serde_json::from_str(&text).ok()?;
    (report.schema == RUN_REPORT_SCHEMA).then_some(report)
}
