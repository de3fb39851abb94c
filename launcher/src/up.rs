//! `lcx up`: server + sim + N agents on this machine, progress, summary.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use lcx_common::child::{CpuList, Proc, binary, tail};
use lcx_proto::agent_api::RunSummary;
use lcx_proto::holes::obstacle_topology;
use lcx_proto::server_api::{Curve, Health};
use lcx_proto::sim_api::{Clock, Health as SimHealth, WorldState};

pub use crate::command_lines::Transport;
use crate::command_lines::{self, SimPlan, WorldPreset};
use crate::fault_proxy::FaultProxy;
use crate::plot;
use crate::topology::{self, RunTopology};
use lcx_common::tokens::Tokens;
use lcx_faults::FaultConfig;

/// Everything `lcx up` can be told.
#[derive(Debug, Clone, clap::Args)]
pub struct UpArgs {
    /// Policy: an ONNX file, `lcca` or `greedy` (default: models/policy.onnx
    /// when it exists, else `lcca`).
    #[arg(long)]
    pub policy: Option<String>,
    /// Use the sampled outputs of an ONNX policy.
    #[arg(long)]
    pub stochastic: bool,
    /// Agents decide at every tick, even where the policy could hold its
    /// command over several ticks in one request (same behaviour, more requests).
    #[arg(long)]
    pub no_hold: bool,
    /// How agents send acts to the sim: `unix` (one WebSocket each, on a
    /// Unix socket of the sim), `ws` (the same on its TCP port) or `http` (a
    /// request per act). The last two are slower; for comparisons.
    #[arg(long, value_enum, default_value_t = Transport::Unix)]
    pub sim_transport: Transport,
    /// Map seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of obstacles.
    #[arg(long, default_value_t = 10, conflicts_with = "occupancy")]
    pub obstacles: u32,
    /// Target obstacle occupancy instead of a count (e.g. 0.227).
    #[arg(long)]
    pub occupancy: Option<f64>,
    /// Landmark destruction probability p_l.
    #[arg(long, default_value_t = 0.0)]
    pub destroy: f64,
    /// Number of agents.
    #[arg(long, default_value_t = 4)]
    pub agents: u32,
    /// lockstep (as fast as the CPUs allow) or realtime (50 Hz).
    #[arg(long, default_value_t = Clock::Lockstep)]
    pub clock: Clock,
    /// Stop once the server has received this many observations.
    #[arg(long, default_value_t = 1500)]
    pub observations: u64,
    /// Stop after this many sim decision ticks instead (or as well).
    #[arg(long)]
    pub ticks: Option<u64>,
    /// Give up after this many seconds of wall time.
    #[arg(long, default_value_t = 1800)]
    pub max_seconds: u64,
    /// Output folder (default runs/<unix time>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Folder holding lcx-server, lcx-sim and lcx-agent (default: next to lcx).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Run server, sim and agents only on these CPUs, e.g. `0` or `0-1,4`
    /// (default: wherever the OS puts them). `lcx bench` gives each
    /// concurrent run its own.
    #[arg(long)]
    pub cpus: Option<CpuList>,
    /// No progress bar (logs a line every few seconds instead).
    #[arg(long)]
    pub quiet: bool,
    /// Print the URL of the live viewer (the server's `/viewer` page, drawing
    /// the sim's world) and keep it live while the run goes on.
    #[arg(long)]
    pub viewer: bool,
    /// Put a fault-injecting proxy (`lcx-faults`) between the agents and the
    /// server, e.g. `drop-req=0.3,drop-resp=0.3,delay=20ms,reset=0.05`
    /// (keys: drop-req, drop-resp, delay, jitter, reset, dup). It is turned
    /// off before the agents' final flush; its counters go in summary.json.
    #[arg(long)]
    pub faults: Option<lcx_faults::FaultConfig>,
    /// When the server dies mid-run, start it again on the same database and
    /// address (the agents carry on by themselves) instead of failing the run.
    #[arg(long)]
    pub restart_server: bool,
    #[command(flatten)]
    pub preset: WorldPreset,
    /// Set by `lcx bench`: no bar, no progress lines, no table.
    #[arg(skip = false)]
    pub embedded: bool,
}

/// What a finished run reports (`summary.json`; `lcx bench` reads it back).
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct RunReport {
    pub policy: String,
    pub seed: u64,
    pub agents: u32,
    /// The world's drive and encoder layout (absent in older summaries:
    /// `bounded` and `lcx`).
    #[serde(default)]
    pub preset: WorldPreset,
    pub observations: u64,
    /// Counts at the target observation (or at the end if fewer arrived).
    pub counts_at_target: [u64; 3],
    pub counts_final: [u64; 3],
    pub wall_s: f64,
    /// The sim's last tick seen by the launcher's watch.
    pub ticks: u64,
    /// The tick the target observation was made at (the last one's, if
    /// fewer arrived), as its agent reported it: the run's time to the
    /// target, exact in lockstep (absent with agents that do not report
    /// ticks).
    #[serde(default)]
    pub ticks_at_target: Option<u64>,
    pub requests: u64,
    pub retries: u64,
    pub bytes_up: u64,
    pub bytes_down: u64,
    pub agent_summaries: Vec<RunSummary>,
    /// The complex's b0/b1 against the world's holes (absent when the server
    /// keeps no Betti numbers or the sim's ground truth could not be read).
    #[serde(default)]
    pub topology: Option<RunTopology>,
    /// Times the server was started again after dying (`--restart-server`).
    #[serde(default)]
    pub server_restarts: u32,
    /// The fault proxy's setting and counters at the end (`--faults`).
    #[serde(default)]
    pub faults: Option<lcx_faults::FaultsStatus>,
    pub failures: Vec<String>,
}

fn default_policy(repo_hint: &Path) -> String {
    let shipped = repo_hint.join("models/policy.onnx");
    if shipped.exists() {
        shipped.display().to_string()
    } else {
        "lcca".into()
    }
}

/// Runs one exploration; returns the report (also written to `out/summary.json`).
pub async fn up(args: UpArgs) -> anyhow::Result<RunReport> {
    let out = out_dir(&args)?;
    let policy = resolve_policy(&args)?;
    let started = Instant::now();
    let mut run = Run::start(&args, &out, &policy).await?;
    if args.viewer {
        println!(
            "live viewer: {}/viewer?sim={} (until the run ends)",
            run.server_url, run.sim_url
        );
    }
    let watched = watch(&args, &mut run, started).await;
    let mut failures = watched.failures;
    let server_restarts = run.server_restarts;
    let stopped = run.stop(&mut failures, watched.interrupted).await;
    // A server that died takes its curve along: keep the last one read
    // during the run, say so, and still write every output.
    let curve = match stopped.curve {
        Some(curve) => curve,
        None => {
            let last = watched.last_curve.unwrap_or_default();
            failures.push(format!(
                "could not read the curve from the server at the end; curve.csv holds the last one read during the run ({} observations)",
                last.observations
            ));
            last
        }
    };
    // The agents are stopped once the target is seen, so a few more
    // observations arrive, as many as timing lets: the outputs describe the
    // run up to the target, which a lockstep run makes the same every time.
    let target_curve = up_to(&curve, args.observations);
    let run_topology = stopped.world.as_ref().and_then(|w| {
        topology::run_topology(
            &target_curve,
            args.observations,
            obstacle_topology(&w.arena, &w.obstacles),
        )
    });
    let mut report = report(
        &args,
        policy,
        &curve,
        &stopped.summaries,
        watched.ticks,
        started,
        failures,
    );
    report.topology = run_topology;
    report.server_restarts = server_restarts;
    report.faults = stopped.faults;
    write_outputs(&args, &out, &target_curve, &report)?;
    if !args.embedded {
        print_summary(&report, args.observations, &out);
    }
    if watched.interrupted {
        bail!("interrupted; partial results in {}", out.display());
    }
    if !report.failures.is_empty() {
        bail!("run failed:\n{}", report.failures.join("\n"));
    }
    Ok(report)
}

/// The run folder (created), `runs/<unix time>` unless `--out` names one.
fn out_dir(args: &UpArgs) -> anyhow::Result<PathBuf> {
    let out = args.out.clone().unwrap_or_else(|| {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        PathBuf::from(format!("runs/{now}"))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    Ok(out)
}

/// `--policy`, or the shipped model, checked to exist when it is a file.
fn resolve_policy(args: &UpArgs) -> anyhow::Result<String> {
    let policy = args
        .policy
        .clone()
        .unwrap_or_else(|| default_policy(Path::new(".")));
    if policy.ends_with(".onnx") && !Path::new(&policy).exists() {
        bail!("policy file {policy} does not exist");
    }
    Ok(policy)
}

/// A run's processes and where they listen.
struct Run {
    server: Proc,
    sim: Proc,
    agents: Vec<Proc>,
    /// Between the agents and the server, with `--faults`.
    faults: Option<FaultProxy>,
    /// The server's program and command line (fixed to the address it
    /// bound), to start it again with `--restart-server`.
    server_program: PathBuf,
    server_argv: Vec<String>,
    cpus: Option<Vec<usize>>,
    server_restarts: u32,
    server_url: String,
    sim_url: String,
    /// The sim's Unix socket, removed after the sim (a killed sim leaves it).
    socket: Option<PathBuf>,
    client: reqwest::Client,
    /// The run folder.
    out: PathBuf,
}

impl Run {
    /// Starts the server (on a fresh database in the run folder), the sim,
    /// then the agents, each learning the others' addresses.
    async fn start(args: &UpArgs, out: &Path, policy: &str) -> anyhow::Result<Self> {
        let bin = |name: &str| binary(args.bin_dir.as_deref(), name);
        let cpus = args.cpus.as_ref().map(|c| c.0.as_slice());
        let spawn = |name: &str, program: &str, argv: &[String], log: &str| {
            Proc::spawn(name, &bin(program), argv, out.join(log), cpus)
                .with_context(|| format!("build {program} with `cargo build --release`"))
        };
        let db = out.join("server.db");
        for suffix in ["", "-wal", "-shm"] {
            let _ = std::fs::remove_file(format!("{}{suffix}", db.display()));
        }
        // Each agent posts only as itself: a token per agent id the sim gives out.
        let tokens = out.join("tokens");
        Tokens::generate(0..u64::from(args.agents))?.write(&tokens)?;
        let mut server = spawn(
            "server",
            "lcx-server",
            &command_lines::server(&db, "127.0.0.1:0", &tokens),
            "server.log",
        )?;
        let server_url = server.address(Duration::from_secs(30)).await?;
        let server_addr = server_url.trim_start_matches("http://").to_owned();
        let faults = match &args.faults {
            Some(spec) => Some(
                FaultProxy::start(
                    &bin("lcx-faults"),
                    spec,
                    &server_addr,
                    args.seed,
                    out.join("faults.log"),
                    cpus,
                )
                .await?,
            ),
            None => None,
        };
        let agents_server_url = faults
            .as_ref()
            .map_or(server_url.clone(), |f| f.url.clone());

        let socket = (args.sim_transport == Transport::Unix).then(sim_socket_path);
        let plan = sim_plan(args, socket.clone());
        let mut sim = spawn("sim", "lcx-sim", &plan.sim_args(), "sim.log")?;
        let sim_url = sim.address(Duration::from_secs(60)).await?;
        tracing::debug!(%server_url, %sim_url, %policy, out = %out.display(), "server and sim up");

        let mut agents = Vec::new();
        for i in 0..args.agents {
            let argv = plan.agent_args(i, &sim_url, &agents_server_url, policy, &tokens);
            let name = format!("agent-{i}");
            agents.push(spawn(&name, "lcx-agent", &argv, &format!("{name}.log"))?);
        }
        let client = reqwest::Client::builder()
            .timeout(Duration::from_secs(5))
            .build()?;
        Ok(Self {
            server,
            sim,
            agents,
            faults,
            server_program: bin("lcx-server"),
            server_argv: command_lines::server(&db, &server_addr, &tokens),
            cpus: cpus.map(<[usize]>::to_vec),
            server_restarts: 0,
            server_url,
            sim_url,
            socket,
            client,
            out: out.to_path_buf(),
        })
    }

    /// With `--restart-server`: when the server has died, starts it again
    /// on the same database and address; a failure line if that fails.
    async fn restart_dead_server(&mut self) -> Option<String> {
        let status = self.server.exited()?;
        self.server_restarts += 1;
        tracing::warn!(%status, restarts = self.server_restarts, "the server died; starting it again");
        let log = self
            .out
            .join(format!("server-{}.log", self.server_restarts));
        let cpus = self.cpus.as_deref();
        let restarted =
            match Proc::spawn("server", &self.server_program, &self.server_argv, log, cpus) {
                Ok(mut p) => p
                    .address(Duration::from_secs(30))
                    .await
                    .map(|_| p)
                    .map_err(anyhow::Error::from),
                Err(e) => Err(e.into()),
            };
        match restarted {
            Ok(p) => {
                self.server = p;
                None
            }
            Err(e) => Some(format!(
                "the server died ({status}) and could not be started again: {e:#}"
            )),
        }
    }

    /// A failure line for every child that has exited.
    fn exited(&mut self) -> Vec<String> {
        let mut failures = Vec::new();
        for p in std::iter::once(&mut self.server)
            .chain(std::iter::once(&mut self.sim))
            .chain(self.faults.as_mut().map(|f| &mut f.proc))
            .chain(self.agents.iter_mut())
        {
            if let Some(status) = p.exited() {
                failures.push(format!(
                    "{} exited unexpectedly ({status}); last log lines:\n{}",
                    p.name,
                    tail(&p.log)
                ));
            }
        }
        failures
    }

    /// Stops the agents first (their final flush needs the server), then
    /// reads the curve, then stops the sim and the server. An unclean exit is
    /// a failure unless the run already failed or was interrupted.
    async fn stop(mut self, failures: &mut Vec<String>, interrupted: bool) -> Stopped {
        // faults off, so that the agents' final flush goes through
        if let Some(f) = &self.faults
            && let Err(e) = f.set(&self.client, &FaultConfig::NONE).await
        {
            failures.push(format!("could not turn the fault proxy off: {e:#}"));
        }
        for a in &self.agents {
            a.terminate();
        }
        let mut summaries = Vec::new();
        for a in self.agents.iter_mut() {
            let (status, stdout) = a.stop(Duration::from_secs(10)).await;
            match stdout
                .lines()
                .rev()
                .find(|l| l.trim_start().starts_with('{'))
                .map(serde_json::from_str::<RunSummary>)
            {
                Some(Ok(summary)) => summaries.push(summary),
                // a summary this launcher cannot read is a failure, not zeros
                Some(Err(e)) => failures.push(format!(
                    "{} printed a summary line this launcher cannot read: {e}",
                    a.name
                )),
                None if status.is_some_and(|s| s.success()) => {
                    failures.push(format!("{} exited without a summary line", a.name))
                }
                None => {}
            }
            if !status.is_some_and(|s| s.success()) && failures.is_empty() && !interrupted {
                failures.push(format!(
                    "{} did not exit cleanly ({status:?}); see {}",
                    a.name,
                    a.log.display()
                ));
            }
        }
        let curve = get_json(&self.client, &format!("{}/complex/curve", self.server_url)).await;
        // The map and the world it describes, for inspection and the topology figures.
        let complex = get_text(&self.client, &format!("{}/complex", self.server_url)).await;
        let world_text = get_text(&self.client, &format!("{}/world", self.sim_url)).await;
        let world = world_text
            .as_deref()
            .and_then(|t| serde_json::from_str::<WorldState>(t).ok());
        for (name, text) in [("complex.json", complex), ("world.json", world_text)] {
            if let Some(text) = text
                && let Err(e) = std::fs::write(self.out.join(name), text)
            {
                tracing::warn!(error = %e, file = name, "could not save");
            }
        }
        let mut faults = None;
        if let Some(f) = &mut self.faults {
            faults = f.status(&self.client).await.ok();
            let _ = f.proc.stop(Duration::from_secs(5)).await;
        }
        let _ = self.sim.stop(Duration::from_secs(5)).await;
        if let Some(path) = &self.socket {
            let _ = std::fs::remove_file(path);
        }
        let (server_status, _) = self.server.stop(Duration::from_secs(10)).await;
        if !server_status.is_some_and(|s| s.success()) && failures.is_empty() && !interrupted {
            failures.push(format!("server did not exit cleanly ({server_status:?})"));
        }
        Stopped {
            summaries,
            curve,
            world,
            faults,
        }
    }
}

/// What the processes left behind once stopped.
struct Stopped {
    /// Each agent's one-line JSON summary, in agent order.
    summaries: Vec<RunSummary>,
    /// The server's curve, read before it was stopped.
    curve: Option<Curve>,
    /// The sim's ground truth at the end, read before it was stopped.
    world: Option<WorldState>,
    /// The fault proxy's counters, read before it was stopped.
    faults: Option<lcx_faults::FaultsStatus>,
}

fn sim_plan(args: &UpArgs, socket: Option<PathBuf>) -> SimPlan {
    SimPlan {
        clock: args.clock,
        agents: args.agents,
        spare_slots: 0,
        seed: args.seed,
        destroy: args.destroy,
        occupancy: args.occupancy,
        obstacles: args.obstacles,
        socket,
        transport: args.sim_transport,
        stochastic: args.stochastic,
        no_hold: args.no_hold,
        preset: args.preset,
    }
}

/// A short path in the temp folder: a socket path has at most 107 bytes, and
/// run folders can be deep. The sim removes it when it exits.
fn sim_socket_path() -> PathBuf {
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    std::env::temp_dir().join(format!("lcx-sim-{}-{n}.sock", std::process::id()))
}

/// How often the watch reads the whole curve, so that a server that dies
/// mid-run leaves a curve behind.
const CURVE_EVERY: Duration = Duration::from_secs(5);

/// How the watch ended.
struct Watched {
    /// The server's curve as last read during the run.
    last_curve: Option<Curve>,
    failures: Vec<String>,
    /// The sim's last tick seen.
    ticks: u64,
    /// Stopped by a shutdown signal rather than by reaching the target.
    interrupted: bool,
}

/// Polls the server and the sim four times a second, showing progress,
/// until the target is reached, a child exits, time runs out or a shutdown
/// signal arrives.
async fn watch(args: &UpArgs, run: &mut Run, started: Instant) -> Watched {
    let bar = progress_bar(args);
    let mut last_log = Instant::now();
    let mut ticks = 0u64;
    let mut failures = Vec::new();
    let mut last_curve = None;
    let mut curve_read = Instant::now();
    let shutdown = lcx_common::shutdown::signal();
    tokio::pin!(shutdown);
    let interrupted = loop {
        tokio::select! {
            _ = &mut shutdown => break true,
            _ = tokio::time::sleep(Duration::from_millis(250)) => {}
        }
        if args.restart_server {
            failures.extend(run.restart_dead_server().await);
        }
        failures.extend(run.exited());
        if !failures.is_empty() {
            break false;
        }
        let health: Option<Health> =
            get_json(&run.client, &format!("{}/healthz", run.server_url)).await;
        let sim_health: Option<SimHealth> =
            get_json(&run.client, &format!("{}/healthz", run.sim_url)).await;
        ticks = sim_health.map_or(ticks, |h| h.tick);
        if curve_read.elapsed() >= CURVE_EVERY {
            curve_read = Instant::now();
            if let Some(curve) =
                get_json::<Curve>(&run.client, &format!("{}/complex/curve", run.server_url)).await
            {
                last_curve = Some(curve);
            }
        }
        let observations = health.map_or(0, |h| h.observations);
        let rate = observations as f64 / started.elapsed().as_secs_f64().max(1e-3);
        bar.set_position(observations.min(args.observations));
        bar.set_message(format!("tick {ticks}  {rate:.0} obs/s"));
        if args.quiet && !args.embedded && last_log.elapsed() > Duration::from_secs(5) {
            tracing::info!(
                observations,
                ticks,
                rate = format!("{rate:.0}/s"),
                "progress"
            );
            last_log = Instant::now();
        }
        if observations >= args.observations || args.ticks.is_some_and(|t| ticks >= t) {
            break false;
        }
        if started.elapsed() > Duration::from_secs(args.max_seconds) {
            failures.push(format!(
                "gave up after {} s with {observations} observations",
                args.max_seconds
            ));
            break false;
        }
    };
    bar.finish_and_clear();
    Watched {
        last_curve,
        failures,
        ticks,
        interrupted,
    }
}

fn progress_bar(args: &UpArgs) -> ProgressBar {
    let bar = if args.quiet || args.embedded {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(args.observations)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:32}] {pos}/{len} obs  {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}

/// The first `n` observations of `curve` (all of it when it has fewer).
fn up_to(curve: &Curve, n: u64) -> Curve {
    fn cut<T: Clone>(v: &[T], n: u64) -> Vec<T> {
        v[..v.len().min(n as usize)].to_vec()
    }
    Curve {
        observations: curve.observations.min(n),
        counts: cut(&curve.counts, n),
        requests: cut(&curve.requests, n),
        bytes: cut(&curve.bytes, n),
        b0: cut(&curve.b0, n),
        b1: cut(&curve.b1, n),
        ticks: cut(&curve.ticks, n),
    }
}

/// The tick of observation `n` (of the last one when fewer arrived).
fn tick_at(curve: &Curve, n: u64) -> Option<u64> {
    let i = (n as usize).min(curve.ticks.len()).checked_sub(1)?;
    curve.ticks[i]
}

fn report(
    args: &UpArgs,
    policy: String,
    curve: &Curve,
    summaries: &[RunSummary],
    ticks: u64,
    started: Instant,
    failures: Vec<String>,
) -> RunReport {
    let at = curve
        .counts
        .get(args.observations.saturating_sub(1) as usize)
        .or(curve.counts.last())
        .copied()
        .unwrap_or([0; 3]);
    let sum = |field: fn(&RunSummary) -> u64| summaries.iter().map(field).sum::<u64>();
    RunReport {
        policy,
        seed: args.seed,
        agents: args.agents,
        preset: args.preset,
        observations: curve.observations,
        counts_at_target: at,
        counts_final: curve.counts.last().copied().unwrap_or([0; 3]),
        ticks_at_target: tick_at(curve, args.observations),
        wall_s: started.elapsed().as_secs_f64(),
        ticks,
        requests: sum(|s| s.metrics.requests),
        retries: sum(|s| s.metrics.retries),
        bytes_up: sum(|s| s.metrics.bytes_up),
        bytes_down: sum(|s| s.metrics.bytes_down),
        agent_summaries: summaries.to_vec(),
        topology: None,
        server_restarts: 0,
        faults: None,
        failures,
    }
}

/// `curve.csv`, `curve.png` (a warning when it cannot be drawn) and
/// `summary.json` in the run folder.
fn write_outputs(
    args: &UpArgs,
    out: &Path,
    curve: &Curve,
    report: &RunReport,
) -> anyhow::Result<()> {
    std::fs::write(out.join("curve.csv"), plot::curve_csv(curve, &args.preset))?;
    let title = format!(
        "{} agents, policy {}, seed {}",
        args.agents,
        short(&report.policy),
        args.seed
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

/// GET `url` as text; `None` when the request fails or is not a 200.
async fn get_text(client: &reqwest::Client, url: &str) -> Option<String> {
    let response = client.get(url).send().await.ok()?;
    if !response.status().is_success() {
        return None;
    }
    response.text().await.ok()
}

/// GET `url` as JSON; `None` when the request or the parse fails (a child
/// that is busy or gone is reported elsewhere, by its exit status).
async fn get_json<T: serde::de::DeserializeOwned>(
    client: &reqwest::Client,
    url: &str,
) -> Option<T> {
    client.get(url).send().await.ok()?.json().await.ok()
}

fn short(policy: &str) -> &str {
    Path::new(policy)
        .file_name()
        .and_then(|s| s.to_str())
        .unwrap_or(policy)
}

fn print_summary(r: &RunReport, target: u64, out: &Path) {
    println!();
    println!("| figure                         | value |");
    println!("|--------------------------------|-------|");
    println!("| policy                         | {} |", short(&r.policy));
    println!(
        "| agents, seed                   | {}, {} |",
        r.agents, r.seed
    );
    println!("| observations received          | {} |", r.observations);
    println!(
        "| 0/1/2-simplices at {target:<5}       | {} / {} / {} |",
        r.counts_at_target[0], r.counts_at_target[1], r.counts_at_target[2]
    );
    println!(
        "| 0/1/2-simplices at the end     | {} / {} / {} |",
        r.counts_final[0], r.counts_final[1], r.counts_final[2]
    );
    println!("| sim ticks                      | {} |", r.ticks);
    println!("| wall time                      | {:.1} s |", r.wall_s);
    println!(
        "| server requests (retries)      | {} ({}) |",
        r.requests, r.retries
    );
    println!(
        "| bytes up / down                | {} / {} |",
        r.bytes_up, r.bytes_down
    );
    if let Some(f) = &r.faults {
        let c = &f.counters;
        println!(
            "| faults: requests, dropped (req / resp), resets, dups | {}, {} / {}, {}, {} |",
            c.requests, c.dropped_requests, c.dropped_responses, c.resets, c.duplicates
        );
    }
    if r.server_restarts > 0 {
        println!("| server restarts                | {} |", r.server_restarts);
    }
    if let Some(t) = &r.topology {
        let from =
            |o: Option<u64>| o.map_or_else(|| "not by the end".to_owned(), |n| n.to_string());
        println!(
            "| obstacles (at the wall), holes | {} ({}), {} |",
            t.world.obstacles, t.world.wall_touching, t.world.holes
        );
        println!(
            "| b0 / b1 at {target:<5}             | {} / {} |",
            t.betti_at_target[0], t.betti_at_target[1]
        );
        println!(
            "| one piece from observation     | {} |",
            from(t.connected_from)
        );
        println!(
            "| b1 = holes from observation    | {} |",
            from(t.holes_match_from)
        );
    }
    let found: u64 = r.counts_final.iter().sum();
    if found > 0 {
        println!(
            "| requests per simplex found     | {:.3} |",
            r.requests as f64 / found as f64
        );
    }
    println!("| results                        | {} |", out.display());
}
