//! `lcx soak`: the system under faults until N observations, then the
//! books are checked.
//!
//! One [`Run`] on loopback: the server (with tokens), an `lcx-faults` proxy
//! between the agents and the server, the sim (lockstep, the bounded
//! preset) and N agents that keep their records. While the server gathers
//! observations, the server is SIGKILLed and started again on the same
//! database and address (`--server-kills`), and agents are SIGKILLed and
//! replaced by new robots (`--agent-kills`; a replacement is a new agent
//! id, because an agent keeps its sequence numbers in memory only). Kills
//! are spread evenly over the observation target. At the target the faults
//! are turned off, the agents stop (final flush, replica written), and the
//! books are checked over the server's HTTP API (`books`); the peak
//! resident memory (VmHWM) of every process is reported.
//!
//! Results go to `soak.json` and `soak.md` in the run folder.

mod books;
mod markdown;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use lcx_common::child::Proc;
use lcx_proto::agent_api::RunSummary;
use lcx_proto::faults_api::{FaultConfig, FaultsStatus};
use lcx_proto::preset::WorldPreset;
use lcx_proto::sim_api::Clock;

use crate::run::{AgentExit, Run};
use crate::settings::{Obstacles, PolicyChoice, Progress, RunSettings, Transport};
use crate::watch::Stall;

/// What a soak is told.
#[derive(Debug, Clone)]
pub struct SoakSettings {
    /// Agents at the start.
    pub agents: u32,
    /// The soak ends once the server holds this many observations.
    pub observations: u64,
    /// The faults between the agents and the server.
    pub faults: FaultConfig,
    /// Times the server is SIGKILLed and started again.
    pub server_kills: u32,
    /// Agents SIGKILLed and replaced by a new robot.
    pub agent_kills: u32,
    pub policy: PolicyChoice,
    /// Map and fault seed.
    pub seed: u64,
    /// The soak fails after this many seconds.
    pub max_seconds: u64,
    /// The soak fails once this many sim ticks pass with no new observation.
    pub stall_ticks: u64,
    /// Folder holding the binaries (`None`: next to `lcx`).
    pub bin_dir: Option<PathBuf>,
}

impl SoakSettings {
    /// The run a soak drives: lockstep, 10 obstacles, the bounded preset,
    /// acts over WebSockets on TCP, a registration for every replacement.
    fn run_settings(&self) -> RunSettings {
        RunSettings {
            policy: self.policy.clone(),
            sim_transport: Transport::Ws,
            seed: self.seed,
            obstacles: Obstacles::Count(10),
            destroy: 0.0,
            agents: self.agents,
            spare_agents: self.agent_kills,
            clock: Clock::Lockstep,
            observations: self.observations,
            max_seconds: self.max_seconds,
            stall_ticks: Some(self.stall_ticks),
            bin_dir: self.bin_dir.clone(),
            progress: Progress::Lines,
            faults: Some(self.faults),
            agent_records: true,
            preset: WorldPreset::BOUNDED,
            ..RunSettings::default()
        }
    }
}

/// What `soak.json` holds.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct SoakReport {
    pub agents: u32,
    pub agents_started: u32,
    pub target: u64,
    pub faults: String,
    pub server_kills: u32,
    pub agent_kills: u32,
    pub wall_s: f64,
    /// Observations the server holds at the end.
    pub stored: u64,
    /// Distinct (agent, seq) the agents logged.
    pub logged: u64,
    /// Of those, the ones the agents' records say were acknowledged.
    pub acknowledged: u64,
    /// Logged by a killed agent, never acknowledged, and not stored (died
    /// in its outbox).
    pub died_in_outbox: u64,
    /// Observations acknowledged (a live agent's at its exit, a killed
    /// one's by its acknowledgements log) that the server does not hold:
    /// the target is 0.
    pub lost: u64,
    pub simplices: [u64; 3],
    pub agent_requests: u64,
    pub agent_retries: u64,
    pub proxy: Option<FaultsStatus>,
    /// Peak resident memory per process (kB), the largest of each role.
    pub peak_rss_kb: BTreeMap<String, u64>,
    pub panics: u64,
    /// Every check that failed (empty: the soak passed).
    pub failures: Vec<String>,
}

/// How long a live agent may take to flush and exit at the end.
const AGENT_GRACE: Duration = Duration::from_secs(40);
/// How long the server may take to stop.
const SERVER_GRACE: Duration = Duration::from_secs(20);
/// How often the soak looks.
const POLL_EVERY: Duration = Duration::from_millis(200);

/// Runs the soak into the run folder `out` (created); the report is also
/// written to `out/soak.json`. An error when any check failed.
pub async fn soak(settings: &SoakSettings, out: &Path) -> anyhow::Result<SoakReport> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let started = Instant::now();
    let mut run = Run::start(&settings.run_settings(), out).await?;
    let mut peaks = Peaks::default();
    let mut kills = Kills::default();
    let mut failures = drive(&mut run, settings, &mut peaks, &mut kills, started).await?;
    for a in run.live_agents() {
        peaks.note("agent", &a.proc);
    }
    let (exits, proxy_failure) = run.stop_agents(AGENT_GRACE).await;
    failures.extend(proxy_failure);
    let summaries = judge_agents(&exits, &mut failures);
    let server_complex = books::pull_complex(&run.client, &run.server_url).await;
    let stored = crate::http::pull_observations(&run.client, &run.server_url).await;
    let proxy = run.faults_status().await;
    if let Some(f) = &run.faults {
        peaks.note("faults", &f.proc);
    }
    peaks.note("sim", &run.sim);
    peaks.note("server", &run.server);
    let agents = books::AgentRecords::of(&run);
    let server_status = run.shutdown(SERVER_GRACE).await;
    if !server_status.is_some_and(|s| s.success()) {
        failures.push(format!(
            "the server did not stop cleanly ({server_status:?})"
        ));
    }
    let server_complex = server_complex.context("cannot read the server's complex")?;
    let stored = stored.context("cannot read the server's observations")?;
    let books = books::check(&agents, &stored, &server_complex, &mut failures);
    let panics = count_panics(out);
    if panics > 0 {
        failures.push(format!("{panics} panics in the logs of {}", out.display()));
    }
    let report = SoakReport {
        agents: settings.agents,
        agents_started: agents.len() as u32,
        target: settings.observations,
        faults: settings.faults.to_string(),
        server_kills: kills.server,
        agent_kills: kills.agent,
        wall_s: started.elapsed().as_secs_f64(),
        stored: stored.len() as u64,
        logged: books.logged,
        acknowledged: books.acknowledged,
        died_in_outbox: books.died_in_outbox,
        lost: books.lost,
        simplices: server_complex.counts(),
        agent_requests: summaries.iter().map(|s| s.metrics.requests).sum(),
        agent_retries: summaries.iter().map(|s| s.metrics.retries).sum(),
        proxy,
        peak_rss_kb: peaks.0,
        panics,
        failures,
    };
    let md = markdown::markdown(&report);
    std::fs::write(out.join("soak.json"), serde_json::to_vec_pretty(&report)?)?;
    std::fs::write(out.join("soak.md"), &md)?;
    println!("{md}");
    if !report.failures.is_empty() {
        bail!("soak failed:\n{}", report.failures.join("\n"));
    }
    Ok(report)
}

/// Kills done so far.
#[derive(Debug, Default)]
struct Kills {
    server: u32,
    agent: u32,
}

/// Watches the run to the target, doing every kill as it falls due;
/// returns the failures seen on the way.
async fn drive(
    run: &mut Run,
    settings: &SoakSettings,
    peaks: &mut Peaks,
    kills: &mut Kills,
    started: Instant,
) -> anyhow::Result<Vec<String>> {
    let mut events = schedule(
        settings.observations,
        settings.server_kills,
        settings.agent_kills,
    )
    .into_iter()
    .peekable();
    let mut last_log = Instant::now();
    let mut stall = Stall::new(&run.settings);
    loop {
        tokio::time::sleep(POLL_EVERY).await;
        peaks.note_run(run);
        let failures = run.exited();
        if !failures.is_empty() {
            return Ok(failures);
        }
        let polled = run.poll().await;
        let observations = polled.observations.unwrap_or(0);
        let tick = polled.tick.unwrap_or(0);
        match polled.observations {
            Some(o) => {
                if let Some(stalled) = stall.check(o, tick) {
                    return Ok(vec![stalled]);
                }
            }
            None => stall.reset(tick),
        }
        if last_log.elapsed() > Duration::from_secs(5) {
            tracing::info!(
                observations,
                target = settings.observations,
                server_kills = kills.server,
                agent_kills = kills.agent,
                "soak"
            );
            last_log = Instant::now();
        }
        if started.elapsed() > Duration::from_secs(settings.max_seconds) {
            return Ok(vec![format!(
                "only {observations} of {} observations after {} s",
                settings.observations, settings.max_seconds
            )]);
        }
        // every kill that is due happens, even past the target
        let Some(&(_, is_server)) = events.peek().filter(|&&(at, _)| observations >= at) else {
            if observations >= settings.observations {
                return Ok(Vec::new());
            }
            continue;
        };
        events.next();
        if is_server {
            kills.server += 1;
            tracing::info!(observations, "SIGKILL the server, then start it again");
            run.kill_server().await?;
            stall.reset(run.poll().await.tick.unwrap_or(tick));
        } else {
            let victim = kills.agent as usize % settings.agents as usize;
            kills.agent += 1;
            tracing::info!(observations, agent = %run.agents[victim].proc.name, "SIGKILL an agent, then start a new robot");
            peaks.note("agent", &run.agents[victim].proc);
            run.kill_agent(victim).await;
            run.add_agent()?;
        }
    }
}

/// The live agents' summaries; an agent that did not exit cleanly with
/// everything acknowledged is a failure.
fn judge_agents(exits: &[AgentExit], failures: &mut Vec<String>) -> Vec<RunSummary> {
    let mut summaries = Vec::new();
    for exit in exits {
        match &exit.summary {
            Ok(Some(s)) if exit.clean() && s.unacked_at_exit == 0 => summaries.push(s.clone()),
            Ok(Some(s)) => failures.push(format!(
                "{} ended with {:?} and {} unacknowledged",
                exit.name, exit.status, s.unacked_at_exit
            )),
            Ok(None) => failures.push(format!(
                "{} printed no summary ({:?})",
                exit.name, exit.status
            )),
            Err(e) => failures.push(format!(
                "{} printed a summary this launcher cannot read ({:?}): {e}",
                exit.name, exit.status
            )),
        }
    }
    summaries
}

/// The kill schedule: `(observations, is_server)`, spread evenly.
fn schedule(target: u64, server_kills: u32, agent_kills: u32) -> Vec<(u64, bool)> {
    let mut kinds = Vec::new();
    for i in 0..server_kills.max(agent_kills) {
        if i < server_kills {
            kinds.push(true);
        }
        if i < agent_kills {
            kinds.push(false);
        }
    }
    let n = kinds.len() as u64;
    kinds
        .into_iter()
        .enumerate()
        .map(|(i, server)| (target * (i as u64 + 1) / (n + 1), server))
        .collect()
}

/// Peak resident memory per role (kB), the largest seen.
#[derive(Debug, Default)]
struct Peaks(BTreeMap<String, u64>);

impl Peaks {
    fn note(&mut self, role: &str, proc: &Proc) {
        if let Some(kb) = vm_hwm(proc) {
            let entry = self.0.entry(role.to_owned()).or_default();
            *entry = (*entry).max(kb);
        }
    }

    /// Every live process of the run.
    fn note_run(&mut self, run: &Run) {
        self.note("server", &run.server);
        if let Some(f) = &run.faults {
            self.note("faults", &f.proc);
        }
        self.note("sim", &run.sim);
        for a in run.live_agents() {
            self.note("agent", &a.proc);
        }
    }
}

/// Peak resident memory of a process so far (kB), from `/proc`.
fn vm_hwm(proc: &Proc) -> Option<u64> {
    let pid = proc.child.id()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Lines with "panicked" in every log of the run folder.
fn count_panics(out: &Path) -> u64 {
    let Ok(dir) = std::fs::read_dir(out) else {
        return 0;
    };
    dir.flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "log"))
        .filter_map(|e| std::fs::read_to_string(e.path()).ok())
        .map(|t| t.lines().filter(|l| l.contains("panicked")).count() as u64)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kills_are_spread_evenly_and_interleaved() {
        assert_eq!(
            schedule(1000, 3, 1),
            vec![(200, true), (400, false), (600, true), (800, true)]
        );
        assert_eq!(schedule(100, 0, 0), vec![]);
    }
}
