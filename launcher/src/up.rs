//! `lcx up`: one exploration on this machine: start the [`Run`], watch it to
//! the target, stop it, and write the report and the outputs.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use lcx_proto::agent_api::RunSummary;
use lcx_proto::holes::obstacle_topology;
use lcx_proto::radio::RadioSettings;
use lcx_proto::run_report::{RadioReport, RunReport};
use lcx_proto::server_api::Curve;
use lcx_proto::sim_api::WorldState;

use crate::http::{get_json, get_text};
use crate::radio_report::radio_report;
use crate::report::{self, Outcome};
use crate::run::{AgentExit, Run};
use crate::settings::{Progress, RunSettings};
use crate::watch::watch;
use crate::{table, topology};

/// How long each agent may take to flush and exit at the end.
const AGENT_GRACE: Duration = Duration::from_secs(10);
/// How long the server may take to stop.
const SERVER_GRACE: Duration = Duration::from_secs(10);

/// Runs one exploration with `settings` into the run folder `out`
/// (created); returns the report (also written to `out/summary.json`). An
/// error when the run failed or was interrupted, after every output is
/// written.
pub async fn up(settings: &RunSettings, out: &Path) -> anyhow::Result<RunReport> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let started = Instant::now();
    let mut run = Run::start(settings, out).await?;
    if settings.viewer {
        println!(
            "live viewer: {}/viewer?sim={} (until the run ends)",
            run.server_url, run.sim_url
        );
    }
    let watched = watch(&mut run, started).await;
    let mut failures = watched.failures;
    let judge = failures.is_empty() && !watched.interrupted;
    let (exits, proxy_failure) = run.stop_agents(AGENT_GRACE).await;
    failures.extend(proxy_failure);
    let summaries = judge_agents(&exits, judge, &mut failures);
    let collected = collect(&run).await;
    let radio = match settings.radio {
        Some(radio) => Some(collect_radio(&run, radio, &summaries, &mut failures).await),
        None => None,
    };
    let faults = run.faults_status().await;
    let server_restarts = run.server_restarts;
    let server_status = run.shutdown(SERVER_GRACE).await;
    if !server_status.is_some_and(|s| s.success()) && failures.is_empty() && !watched.interrupted {
        failures.push(format!("server did not exit cleanly ({server_status:?})"));
    }
    // A server that died takes its curve along: keep the last one read
    // during the run, say so, and still write every output.
    let curve = collected.curve.unwrap_or_else(|| {
        let last = watched.last_curve.unwrap_or_default();
        failures.push(format!(
            "could not read the curve from the server at the end; curve.csv holds the last one read during the run ({} observations)",
            last.observations
        ));
        last
    });
    // The agents are stopped once the target is seen, so a few more
    // observations arrive, as many as timing lets: the outputs describe the
    // run up to the target, which a lockstep run makes the same every time.
    let target_curve = curve.truncated(settings.observations);
    let outcome = Outcome {
        curve: &curve,
        summaries: &summaries,
        ticks: watched.ticks,
        started,
        failures,
    };
    let mut report = report::report(settings, outcome);
    report.topology = collected.world.as_ref().and_then(|w| {
        let world = obstacle_topology(&w.arena, &w.obstacles);
        topology::run_topology(&target_curve, settings.observations, world)
    });
    report.server_restarts = server_restarts;
    report.faults = faults;
    report.radio = radio;
    if let Some(world) = &collected.world {
        let facts = report::world_facts(world);
        report.warnings = report::world_warnings(settings, &facts);
        report.world = Some(facts);
    }
    for w in &report.warnings {
        tracing::warn!("{w}");
    }
    report::write_outputs(settings, out, &target_curve, &report)?;
    if settings.progress != Progress::Silent {
        let policy = settings.policy.short_name();
        table::print_summary(&report, &policy, settings.observations, out);
    }
    if watched.interrupted {
        bail!("interrupted; partial results in {}", out.display());
    }
    if !report.failures.is_empty() {
        bail!("run failed:\n{}", report.failures.join("\n"));
    }
    Ok(report)
}

/// `runs/<unix time>` under the working folder: a run folder of its own.
pub fn default_out(prefix: &str) -> PathBuf {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    PathBuf::from(format!("runs/{prefix}{now}"))
}

/// The agents' summaries in agent order; a summary that cannot be read is
/// a failure, not zeros. With `judge` (the run had not failed already), an
/// agent that did not exit cleanly is one too.
fn judge_agents(exits: &[AgentExit], judge: bool, failures: &mut Vec<String>) -> Vec<RunSummary> {
    let mut summaries = Vec::new();
    for exit in exits {
        match &exit.summary {
            Ok(Some(summary)) => summaries.push(summary.clone()),
            Err(e) => failures.push(format!(
                "{} printed a summary line this launcher cannot read: {e}",
                exit.name
            )),
            Ok(None) if exit.clean() => {
                failures.push(format!("{} exited without a summary line", exit.name));
            }
            Ok(None) => {}
        }
        if !exit.clean() && judge && failures.is_empty() {
            failures.push(format!(
                "{} did not exit cleanly ({:?}); see {}",
                exit.name,
                exit.status,
                exit.log.display()
            ));
        }
    }
    summaries
}

/// What `lcx up` reads from the servers after the agents stopped.
struct Collected {
    /// The server's curve (`None` when the server did not answer).
    curve: Option<Curve>,
    /// The sim's ground truth at the end.
    world: Option<WorldState>,
}

/// Reads the curve, and saves the map and the world it describes
/// (`complex.json`, `world.json`) for inspection and the topology figures.
/// A radio run's report: the robots' team files against what the base stored.
async fn collect_radio(
    run: &Run,
    radio: RadioSettings,
    summaries: &[RunSummary],
    failures: &mut Vec<String>,
) -> RadioReport {
    let base = crate::http::pull_observations(&run.client, &run.server_url)
        .await
        .unwrap_or_else(|e| {
            failures.push(format!("could not read the base's observations: {e}"));
            Vec::new()
        });
    let agents = run.settings.agents;
    radio_report(radio, &run.out, agents, summaries, &base, failures)
}

async fn collect(run: &Run) -> Collected {
    let curve = get_json(&run.client, &format!("{}/complex/curve", run.server_url)).await;
    let complex = get_text(&run.client, &format!("{}/complex", run.server_url)).await;
    let world_text = get_text(&run.client, &format!("{}/world", run.sim_url)).await;
    let world = world_text
        .as_deref()
        .and_then(|t| serde_json::from_str::<WorldState>(t).ok());
    for (name, text) in [("complex.json", complex), ("world.json", world_text)] {
        if let Some(text) = text
            && let Err(e) = std::fs::write(run.out.join(name), text)
        {
            tracing::warn!(error = %e, file = name, "could not save");
        }
    }
    Collected { curve, world }
}
