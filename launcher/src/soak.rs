//! `lcx soak`: the system under faults until N observations, then the
//! books are checked.
//!
//! On loopback: the server (with tokens), an `lcx-faults` proxy between the
//! agents and the server, the sim (lockstep) and N agents. While the server
//! gathers observations, the server is SIGKILLed and started again on the
//! same database and address (`--server-kills`), and agents are SIGKILLed
//! and replaced by new robots (`--agent-kills`; a replacement is a new
//! agent id, because an agent keeps its sequence numbers in memory only).
//! Kills are spread evenly over the observation target. At the target the
//! faults are turned off, the agents stop (final flush, replica written),
//! and then:
//!
//! - every observation the live agents logged is stored exactly once, with
//!   the landmarks logged; of a killed agent's, only ones it logged (those
//!   still in its outbox when it died were never acknowledged and are
//!   counted apart); nothing from anyone else;
//! - the server's complex equals the complex of the stored observations;
//! - each agent's replica is exactly the server's log up to the replica's
//!   version, so a final sync (the rest of the log applied, as the uplink
//!   pulls it) makes it equal to the server's complex;
//! - no log holds a panic; every agent exited 0 with nothing unacknowledged;
//! - the peak resident memory (VmHWM) of every process is reported.
//!
//! Results go to `soak.json` and `soak.md` in the run folder.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use lcx_common::child::{Proc, binary, tail};
use lcx_common::tokens::Tokens;
use lcx_faults::{FaultConfig, FaultsStatus};
use lcx_proto::LandmarkComplex;
use lcx_proto::agent_api::{ObservationRecord, ReplicaFile, RunSummary};
use lcx_proto::complex::Delta;
use lcx_proto::server_api::{ComplexSnapshot, Health};
use lcx_proto::sim_api::Clock;

use crate::command_lines::{self, SimPlan, Transport, WorldPreset};
use crate::fault_proxy::FaultProxy;

/// Everything `lcx soak` can be told.
#[derive(Debug, Clone, clap::Args)]
pub struct SoakArgs {
    /// Agents at the start.
    #[arg(long, default_value_t = 4)]
    pub agents: u32,
    /// Stop once the server holds this many observations.
    #[arg(long, default_value_t = 2000)]
    pub observations: u64,
    /// The faults between the agents and the server (see `lcx up --faults`).
    #[arg(
        long,
        default_value = "drop-req=0.3,drop-resp=0.3,delay=2ms,jitter=3ms,reset=0.05,dup=0.05"
    )]
    pub faults: FaultConfig,
    /// Times the server is SIGKILLed and started again.
    #[arg(long, default_value_t = 3)]
    pub server_kills: u32,
    /// Agents SIGKILLed and replaced by a new robot.
    #[arg(long, default_value_t = 1)]
    pub agent_kills: u32,
    /// Agents' policy (`greedy` needs no ONNX Runtime).
    #[arg(long, default_value = "greedy")]
    pub policy: String,
    /// Map and fault seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Give up (and fail) after this many seconds.
    #[arg(long, default_value_t = 600)]
    pub max_seconds: u64,
    /// Output folder (default runs/soak-<unix time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Folder holding the binaries (default: next to lcx).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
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
    /// Logged by a killed agent and never acknowledged (died in its outbox).
    pub died_in_outbox: u64,
    /// Observations acknowledged (agents' summaries plus what killed agents
    /// had stored) that the server does not hold: the target is 0.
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

/// One agent process of the soak.
struct Agent {
    proc: Proc,
    log: PathBuf,
    replica: PathBuf,
    killed: bool,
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

fn note_peak(peaks: &mut BTreeMap<String, u64>, role: &str, proc: &Proc) {
    if let Some(kb) = vm_hwm(proc) {
        let entry = peaks.entry(role.to_owned()).or_default();
        *entry = (*entry).max(kb);
    }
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

/// Runs the soak; the report is also written to `out/soak.json`. An error
/// when any check failed.
pub async fn soak(args: SoakArgs) -> anyhow::Result<SoakReport> {
    let out = args.out.clone().unwrap_or_else(|| {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        PathBuf::from(format!("runs/soak-{now}"))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let bin = |name: &str| binary(args.bin_dir.as_deref(), name);
    let started = Instant::now();
    let slots = args.agents + args.agent_kills;
    let tokens = out.join("tokens");
    Tokens::generate(0..u64::from(slots))?.write(&tokens)?;
    let db = out.join("server.db");
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", db.display()));
    }
    // the agents append to their logs: start from none
    for i in 0..slots {
        let _ = std::fs::remove_file(out.join(format!("agent-{i}.jsonl")));
        let _ = std::fs::remove_file(out.join(format!("agent-{i}.replica.json")));
    }
    let mut server = Proc::spawn(
        "server",
        &bin("lcx-server"),
        &command_lines::server(&db, "127.0.0.1:0", &tokens),
        out.join("server.log"),
        None,
    )?;
    let server_url = server.address(Duration::from_secs(30)).await?;
    let server_addr = server_url.trim_start_matches("http://").to_owned();
    let server_argv = command_lines::server(&db, &server_addr, &tokens);
    let mut proxy = FaultProxy::start(
        &bin("lcx-faults"),
        &args.faults,
        &server_addr,
        args.seed,
        out.join("faults.log"),
        None,
    )
    .await?;
    let plan = SimPlan {
        clock: Clock::Lockstep,
        agents: args.agents,
        spare_slots: args.agent_kills,
        seed: args.seed,
        destroy: 0.0,
        occupancy: None,
        obstacles: 10,
        socket: None,
        transport: Transport::Ws,
        stochastic: false,
        no_hold: false,
        preset: WorldPreset::default(),
    };
    let mut sim = Proc::spawn(
        "sim",
        &bin("lcx-sim"),
        &plan.sim_args(),
        out.join("sim.log"),
        None,
    )?;
    let sim_url = sim.address(Duration::from_secs(60)).await?;
    let spawn_agent = |i: u32| -> anyhow::Result<Agent> {
        let log = out.join(format!("agent-{i}.jsonl"));
        let replica = out.join(format!("agent-{i}.replica.json"));
        let mut argv = plan.agent_args(i, &sim_url, &proxy.url, &args.policy, &tokens);
        argv.extend([
            "--observations-log".into(),
            log.display().to_string(),
            "--replica-out".into(),
            replica.display().to_string(),
            "--final-flush".into(),
            "30".into(),
        ]);
        let name = format!("agent-{i}");
        let proc = Proc::spawn(
            &name,
            &bin("lcx-agent"),
            &argv,
            out.join(format!("{name}.log")),
            None,
        )?;
        Ok(Agent {
            proc,
            log,
            replica,
            killed: false,
        })
    };
    let mut agents: Vec<Agent> = (0..args.agents)
        .map(spawn_agent)
        .collect::<Result<_, _>>()?;
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(10))
        .build()?;
    let mut peaks = BTreeMap::new();
    let mut failures = Vec::new();
    let mut events = schedule(args.observations, args.server_kills, args.agent_kills)
        .into_iter()
        .peekable();
    let (mut server_kills, mut agent_kills) = (0u32, 0u32);
    let mut last_log = Instant::now();
    // --- the run -----------------------------------------------------------
    loop {
        tokio::time::sleep(Duration::from_millis(200)).await;
        note_peak(&mut peaks, "server", &server);
        note_peak(&mut peaks, "faults", &proxy.proc);
        note_peak(&mut peaks, "sim", &sim);
        for a in agents.iter().filter(|a| !a.killed) {
            note_peak(&mut peaks, "agent", &a.proc);
        }
        for p in [&mut sim, &mut proxy.proc] {
            if let Some(status) = p.exited() {
                failures.push(format!("{} exited ({status}):\n{}", p.name, tail(&p.log)));
            }
        }
        for a in agents.iter_mut().filter(|a| !a.killed) {
            if let Some(status) = a.proc.exited() {
                failures.push(format!(
                    "{} exited ({status}):\n{}",
                    a.proc.name,
                    tail(&a.proc.log)
                ));
            }
        }
        if !failures.is_empty() {
            break;
        }
        let health: Option<Health> = match client.get(format!("{server_url}/healthz")).send().await
        {
            Ok(r) => r.json().await.ok(),
            Err(_) => None,
        };
        let observations = health.map_or(0, |h| h.observations);
        if last_log.elapsed() > Duration::from_secs(5) {
            tracing::info!(
                observations,
                target = args.observations,
                server_kills,
                agent_kills,
                "soak"
            );
            last_log = Instant::now();
        }
        if started.elapsed() > Duration::from_secs(args.max_seconds) {
            failures.push(format!(
                "only {observations} of {} observations after {} s",
                args.observations, args.max_seconds
            ));
            break;
        }
        // every kill that is due happens, even past the target
        let due = events.peek().is_some_and(|&(at, _)| observations >= at);
        if !due && observations >= args.observations {
            break;
        }
        if let Some(&(_, is_server)) = events.peek()
            && due
        {
            events.next();
            if is_server {
                server_kills += 1;
                tracing::info!(observations, "SIGKILL the server, then start it again");
                let _ = server.child.start_kill();
                let _ = server.child.wait().await;
                tokio::time::sleep(Duration::from_millis(300)).await;
                let log = out.join(format!("server-{server_kills}.log"));
                server = Proc::spawn("server", &bin("lcx-server"), &server_argv, log, None)?;
                server
                    .address(Duration::from_secs(60))
                    .await
                    .context("restarting the server")?;
            } else {
                let victim = agent_kills as usize % args.agents as usize;
                agent_kills += 1;
                let a = &mut agents[victim];
                tracing::info!(observations, agent = %a.proc.name, "SIGKILL an agent, then start a new robot");
                note_peak(&mut peaks, "agent", &a.proc);
                let _ = a.proc.child.start_kill();
                let _ = a.proc.child.wait().await;
                a.killed = true;
                agents.push(spawn_agent(args.agents + agent_kills - 1)?);
            }
        }
    }
    // --- the end: faults off, agents flush and stop --------------------------
    if let Err(e) = proxy.set(&client, &FaultConfig::NONE).await {
        failures.push(format!("could not turn the faults off: {e:#}"));
    }
    for a in agents.iter().filter(|a| !a.killed) {
        note_peak(&mut peaks, "agent", &a.proc);
        a.proc.terminate();
    }
    let mut summaries = Vec::new();
    for a in agents.iter_mut().filter(|a| !a.killed) {
        let (status, stdout) = a.proc.stop(Duration::from_secs(40)).await;
        let summary = stdout
            .lines()
            .rev()
            .find(|l| l.trim_start().starts_with('{'))
            .and_then(|l| serde_json::from_str::<RunSummary>(l).ok());
        match summary {
            Some(s) if status.is_some_and(|s| s.success()) && s.unacked_at_exit == 0 => {
                summaries.push(s)
            }
            Some(s) => failures.push(format!(
                "{} ended with {status:?} and {} unacknowledged",
                a.proc.name, s.unacked_at_exit
            )),
            None => failures.push(format!("{} printed no summary ({status:?})", a.proc.name)),
        }
    }
    let server_complex = pull_complex(&client, &server_url).await;
    let proxy_status = proxy.status(&client).await.ok();
    note_peak(&mut peaks, "faults", &proxy.proc);
    note_peak(&mut peaks, "sim", &sim);
    note_peak(&mut peaks, "server", &server);
    let _ = proxy.proc.stop(Duration::from_secs(5)).await;
    let _ = sim.stop(Duration::from_secs(5)).await;
    let (server_status, _) = server.stop(Duration::from_secs(20)).await;
    if !server_status.is_some_and(|s| s.success()) {
        failures.push(format!(
            "the server did not stop cleanly ({server_status:?})"
        ));
    }
    // --- the books -----------------------------------------------------------
    let server_complex = match server_complex {
        Ok(c) => c,
        Err(e) => bail!("cannot read the server's complex: {e:#}"),
    };
    let stored = lcx_server::store::Store::open(&db)?.load_all()?;
    let books = check_books(&agents, &stored, &server_complex, &mut failures);
    let panics = count_panics(&out);
    if panics > 0 {
        failures.push(format!("{panics} panics in the logs of {}", out.display()));
    }
    let report = SoakReport {
        agents: args.agents,
        agents_started: agents.len() as u32,
        target: args.observations,
        faults: args.faults.to_string(),
        server_kills,
        agent_kills,
        wall_s: started.elapsed().as_secs_f64(),
        stored: stored.len() as u64,
        logged: books.logged,
        died_in_outbox: books.died_in_outbox,
        lost: books.lost,
        simplices: server_complex.counts(),
        agent_requests: summaries.iter().map(|s| s.metrics.requests).sum(),
        agent_retries: summaries.iter().map(|s| s.metrics.retries).sum(),
        proxy: proxy_status,
        peak_rss_kb: peaks,
        panics,
        failures,
    };
    std::fs::write(out.join("soak.json"), serde_json::to_vec_pretty(&report)?)?;
    std::fs::write(out.join("soak.md"), markdown(&report))?;
    println!("{}", markdown(&report));
    if !report.failures.is_empty() {
        bail!("soak failed:\n{}", report.failures.join("\n"));
    }
    Ok(report)
}

/// The server's whole complex, page by page (as an agent would pull it).
async fn pull_complex(client: &reqwest::Client, server: &str) -> anyhow::Result<LandmarkComplex> {
    let mut complex = LandmarkComplex::new();
    loop {
        let url = format!("{server}/complex?since={}", complex.version());
        let snap: ComplexSnapshot = client
            .get(url)
            .send()
            .await?
            .error_for_status()?
            .json()
            .await?;
        complex.apply_delta(snap.update.as_ref().context("no update in the page")?)?;
        if !snap.more {
            return Ok(complex);
        }
    }
}

struct Books {
    logged: u64,
    died_in_outbox: u64,
    lost: u64,
}

/// Compares the agents' logs and replicas with what the server stored.
fn check_books(
    agents: &[Agent],
    stored: &[lcx_server::store::StoredObservation],
    server: &LandmarkComplex,
    failures: &mut Vec<String>,
) -> Books {
    let mut by_key: HashMap<(u64, u64), &[u32]> = HashMap::new();
    for o in stored {
        by_key.insert((o.agent, o.seq), &o.landmarks);
    }
    let mut books = Books {
        logged: 0,
        died_in_outbox: 0,
        lost: 0,
    };
    let mut logged_keys = HashSet::new();
    for a in agents {
        let text = std::fs::read_to_string(&a.log).unwrap_or_default();
        let mut lines: Vec<&str> = text.lines().collect();
        // a killed agent may have died half-way through its last line
        if a.killed
            && lines
                .last()
                .is_some_and(|l| serde_json::from_str::<ObservationRecord>(l).is_err())
        {
            lines.pop();
        }
        for line in lines {
            let Ok(r) = serde_json::from_str::<ObservationRecord>(line) else {
                failures.push(format!("{}: unreadable log line {line:?}", a.log.display()));
                continue;
            };
            if !logged_keys.insert((r.agent, r.seq)) {
                continue;
            }
            books.logged += 1;
            match by_key.get(&(r.agent, r.seq)) {
                Some(landmarks) if *landmarks == sorted(&r.landmarks) => {}
                Some(landmarks) => failures.push(format!(
                    "agent {} seq {}: stored {landmarks:?}, logged {:?}",
                    r.agent, r.seq, r.landmarks
                )),
                None if a.killed => books.died_in_outbox += 1,
                None => {
                    books.lost += 1;
                    failures.push(format!(
                        "agent {} seq {} was logged, acknowledged at exit, and is not stored",
                        r.agent, r.seq
                    ));
                }
            }
        }
    }
    let strangers = stored
        .iter()
        .filter(|o| !logged_keys.contains(&(o.agent, o.seq)))
        .count();
    if strangers > 0 {
        failures.push(format!("{strangers} stored observations no agent logged"));
    }
    // the server's complex is the complex of what it stored
    let mut union = LandmarkComplex::without_homology();
    for o in stored {
        let _ = union.insert_observation(&o.landmarks);
    }
    let same =
        union.counts() == server.counts() && server.simplices().iter().all(|s| union.contains(s));
    if !same {
        failures.push(format!(
            "the server's complex {:?} is not the complex of its stored observations {:?}",
            server.counts(),
            union.counts()
        ));
    }
    // each live agent's replica is the server's log up to its version
    for a in agents.iter().filter(|a| !a.killed) {
        let replica: Option<ReplicaFile> = std::fs::read(&a.replica)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok());
        let Some(replica) = replica else {
            failures.push(format!("{} is missing or unreadable", a.replica.display()));
            continue;
        };
        let mut synced = LandmarkComplex::new();
        let applied = synced
            .apply_delta(&Delta {
                from: 0,
                to: replica.version,
                simplices: replica.simplices.clone(),
            })
            .and_then(|_| synced.apply_delta(&server.delta_since(replica.version)));
        let prefix = server.simplices().get(..replica.version as usize)
            == Some(replica.simplices.as_slice());
        if applied.is_err() || !prefix || synced.simplices() != server.simplices() {
            failures.push(format!(
                "agent {}'s replica (version {}) is not the server's log up to its version",
                replica.agent, replica.version
            ));
        }
    }
    books
}

/// Ids as the server stores them: sorted, without repeats.
fn sorted(ids: &[u32]) -> Vec<u32> {
    let mut ids = ids.to_vec();
    ids.sort_unstable();
    ids.dedup();
    ids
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

fn markdown(r: &SoakReport) -> String {
    let c = r.proxy.as_ref().map(|p| &p.counters);
    let peaks: Vec<String> = r
        .peak_rss_kb
        .iter()
        .map(|(k, v)| format!("{k} {:.1} MB", *v as f64 / 1024.0))
        .collect();
    let mut s = String::new();
    s.push_str("| figure | value |\n|---|---|\n");
    s.push_str(&format!(
        "| agents (started in all) | {} ({}) |\n",
        r.agents, r.agents_started
    ));
    s.push_str(&format!("| faults | {} |\n", r.faults));
    s.push_str(&format!(
        "| server SIGKILLed and restarted / agents SIGKILLed and replaced | {} / {} |\n",
        r.server_kills, r.agent_kills
    ));
    if let Some(c) = c {
        s.push_str(&format!(
            "| proxy: requests, dropped requests, dropped answers, resets, duplicates, upstream errors | {}, {}, {}, {}, {}, {} |\n",
            c.requests, c.dropped_requests, c.dropped_responses, c.resets, c.duplicates, c.upstream_errors
        ));
    }
    s.push_str(&format!(
        "| stored / logged observations (target) | {} / {} ({}) |\n",
        r.stored, r.logged, r.target
    ));
    s.push_str(&format!(
        "| died in a killed agent's outbox (never acknowledged) | {} |\n",
        r.died_in_outbox
    ));
    s.push_str(&format!("| acknowledged and lost | {} |\n", r.lost));
    s.push_str(&format!(
        "| simplices | {} / {} / {} |\n",
        r.simplices[0], r.simplices[1], r.simplices[2]
    ));
    s.push_str(&format!(
        "| live agents' requests (retries) | {} ({}) |\n",
        r.agent_requests, r.agent_retries
    ));
    s.push_str(&format!("| peak RSS | {} |\n", peaks.join(", ")));
    s.push_str(&format!("| panics | {} |\n", r.panics));
    s.push_str(&format!("| wall time | {:.1} s |\n", r.wall_s));
    s.push_str(&format!(
        "| checks | {} |\n",
        if r.failures.is_empty() {
            "all passed".to_owned()
        } else {
            format!("{} failed", r.failures.len())
        }
    ));
    s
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
