//! [`Run`]: one run's processes on this machine (the server on a fresh
//! database, a fault proxy when asked, the sim, the agents) from start to
//! stop. `lcx up`, `lcx soak` and every run of `lcx bench` go through it:
//!
//! 1. [`Run::start`] starts them in order, each learning the others'
//!    addresses from their address lines;
//! 2. the caller watches ([`Run::poll`], [`Run::exited`]), and may restart
//!    the server ([`Run::restart_dead_server`], [`Run::kill_server`]) or
//!    replace an agent ([`Run::kill_agent`], [`Run::add_agent`]);
//! 3. [`Run::stop_agents`] turns the faults off and stops the agents (their
//!    final flush needs the server), collecting their summaries;
//! 4. the caller reads what it needs from the server and the sim, still up;
//! 5. [`Run::shutdown`] stops the proxy, the sim and the server.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use lcx_common::child::{Proc, binary, tail};
use lcx_common::tokens::Tokens;
use lcx_proto::agent_api::RunSummary;
use lcx_proto::faults_api::{FaultConfig, FaultsStatus};
use lcx_proto::server_api::Health;
use lcx_proto::sim_api::Health as SimHealth;

use crate::command_lines::{self, SimPlan};
use crate::fault_proxy::FaultProxy;
use crate::http::get_json;
use crate::settings::{RunSettings, Transport};

/// How long a child may take to print its address line.
const ADDRESS_WITHIN: Duration = Duration::from_secs(30);
/// The sim builds its world before it listens, and a restarted server
/// replays its database first.
const SLOW_ADDRESS_WITHIN: Duration = Duration::from_secs(60);

/// A run's processes and where they listen.
pub struct Run {
    pub settings: RunSettings,
    /// The run folder: logs, the database, the tokens, the outputs.
    pub out: PathBuf,
    pub server: Proc,
    pub sim: Proc,
    /// Every agent started, in start order (killed ones included).
    pub agents: Vec<AgentProc>,
    /// Between the agents and the server, with faults in the settings.
    pub faults: Option<FaultProxy>,
    /// The server's command line (fixed to the address it bound), to start
    /// it again on the same database and address.
    server_argv: Vec<String>,
    /// Times the server was started again.
    pub server_restarts: u32,
    pub server_url: String,
    pub sim_url: String,
    /// Where the agents send their server requests (the proxy, if any).
    agents_server_url: String,
    /// The sim's Unix socket, removed after the sim (a killed sim leaves it).
    socket: Option<PathBuf>,
    /// The agents' tokens file.
    tokens: PathBuf,
    /// For the run's own requests (health, curve, proxy control).
    pub client: reqwest::Client,
}

/// One agent process.
pub struct AgentProc {
    pub proc: Proc,
    /// Its index: its name is `agent-<index>`.
    pub index: u32,
    /// SIGKILLed on purpose ([`Run::kill_agent`]).
    pub killed: bool,
}

/// How an agent ended, as [`Run::stop_agents`] saw it.
pub struct AgentExit {
    pub name: String,
    pub log: PathBuf,
    /// `None`: it had to be killed after the grace period.
    pub status: Option<std::process::ExitStatus>,
    /// Its one-line JSON summary: `Ok(None)` when it printed none, `Err`
    /// with the parse error when it printed one this launcher cannot read.
    pub summary: Result<Option<RunSummary>, String>,
}

impl AgentExit {
    /// Exited by itself with status 0.
    pub fn clean(&self) -> bool {
        self.status.is_some_and(|s| s.success())
    }
}

/// What the run's two servers report now.
#[derive(Debug, Clone, Copy, Default)]
pub struct Polled {
    /// Observations the server holds (`None`: it did not answer).
    pub observations: Option<u64>,
    /// The sim's tick (`None`: it did not answer).
    pub tick: Option<u64>,
}

impl Run {
    /// Starts the server (on a fresh database in `out`), the fault proxy
    /// when the settings ask for one, the sim, then the agents.
    pub async fn start(settings: &RunSettings, out: &Path) -> anyhow::Result<Self> {
        let db = out.join("server.db");
        for suffix in ["", "-wal", "-shm"] {
            let _ = std::fs::remove_file(format!("{}{suffix}", db.display()));
        }
        let slots = settings.agents + settings.spare_agents;
        if settings.agent_records {
            // the agents append to their logs: start from none
            for i in 0..slots {
                let _ = std::fs::remove_file(out.join(format!("agent-{i}.jsonl")));
                let _ = std::fs::remove_file(out.join(format!("agent-{i}.acks.jsonl")));
                let _ = std::fs::remove_file(out.join(format!("agent-{i}.replica.json")));
            }
        }
        // Each agent posts and acts only as itself: a token per agent id,
        // written before the server and the sim read it.
        let tokens = out.join("tokens");
        Tokens::generate(0..u64::from(slots))?.write(&tokens)?;
        let mut server = spawn(
            settings,
            out,
            "server",
            "lcx-server",
            &command_lines::server(&db, "127.0.0.1:0", &tokens),
            "server.log",
        )?;
        let server_url = server.address(ADDRESS_WITHIN).await?;
        let server_addr = server_url.trim_start_matches("http://").to_owned();
        let faults = match &settings.faults {
            Some(spec) => Some(start_proxy(settings, out, spec, &server_addr).await?),
            None => None,
        };
        let agents_server_url = faults
            .as_ref()
            .map_or(server_url.clone(), |f| f.url.clone());
        let socket = (settings.sim_transport == Transport::Unix).then(sim_socket_path);
        let plan = SimPlan {
            settings,
            socket: socket.clone(),
        };
        let mut sim = spawn(
            settings,
            out,
            "sim",
            "lcx-sim",
            &plan.sim_args(&tokens),
            "sim.log",
        )?;
        let sim_url = sim.address(SLOW_ADDRESS_WITHIN).await?;
        tracing::debug!(%server_url, %sim_url, policy = %settings.policy, out = %out.display(), "server and sim up");
        let mut run = Self {
            settings: settings.clone(),
            out: out.to_path_buf(),
            server,
            sim,
            agents: Vec::new(),
            faults,
            server_argv: command_lines::server(&db, &server_addr, &tokens),
            server_restarts: 0,
            server_url,
            sim_url,
            agents_server_url,
            socket,
            tokens,
            client: reqwest::Client::builder()
                .timeout(Duration::from_secs(5))
                .build()?,
        };
        for _ in 0..settings.agents {
            run.add_agent()?;
        }
        Ok(run)
    }

    /// Starts one more agent, `agent-<n>` for the n-th started.
    pub fn add_agent(&mut self) -> anyhow::Result<()> {
        let index = self.agents.len() as u32;
        let plan = SimPlan {
            settings: &self.settings,
            socket: self.socket.clone(),
        };
        let mut argv = plan.agent_args(index, &self.sim_url, &self.agents_server_url, &self.tokens);
        if self.settings.agent_records {
            argv.extend(command_lines::agent_record_args(&self.out, index));
        }
        if self.settings.radio.is_some() {
            argv.extend(command_lines::team_out_args(&self.out, index));
            if !self.settings.agent_records {
                argv.extend(command_lines::observations_log_args(&self.out, index));
            }
        }
        let name = format!("agent-{index}");
        let log = format!("{name}.log");
        let proc = spawn(&self.settings, &self.out, &name, "lcx-agent", &argv, &log)?;
        self.agents.push(AgentProc {
            proc,
            index,
            killed: false,
        });
        Ok(())
    }

    /// SIGKILLs agent `index` and waits for it to die.
    pub async fn kill_agent(&mut self, index: usize) {
        let a = &mut self.agents[index];
        let _ = a.proc.child.start_kill();
        let _ = a.proc.child.wait().await;
        a.killed = true;
    }

    /// The agents not killed on purpose.
    pub fn live_agents(&self) -> impl Iterator<Item = &AgentProc> {
        self.agents.iter().filter(|a| !a.killed)
    }

    /// SIGKILLs the server, then starts it again on the same database and
    /// address.
    pub async fn kill_server(&mut self) -> anyhow::Result<()> {
        let _ = self.server.child.start_kill();
        let _ = self.server.child.wait().await;
        tokio::time::sleep(Duration::from_millis(300)).await;
        self.start_server_again()
            .await
            .context("restarting the server")
    }

    /// When the server has died, starts it again on the same database and
    /// address; a failure line if that fails.
    pub async fn restart_dead_server(&mut self) -> Option<String> {
        let status = self.server.exited()?;
        tracing::warn!(%status, restarts = self.server_restarts + 1, "the server died; starting it again");
        self.start_server_again()
            .await
            .err()
            .map(|e| format!("the server died ({status}) and could not be started again: {e:#}"))
    }

    async fn start_server_again(&mut self) -> anyhow::Result<()> {
        self.server_restarts += 1;
        let log = self
            .out
            .join(format!("server-{}.log", self.server_restarts));
        let program = binary(self.settings.bin_dir.as_deref(), "lcx-server");
        let cpus = self.settings.cpus.as_ref().map(|c| c.0.as_slice());
        let mut server = Proc::spawn("server", &program, &self.server_argv, log, cpus)?;
        server.address(SLOW_ADDRESS_WITHIN).await?;
        self.server = server;
        Ok(())
    }

    /// A failure line for every child that has exited, killed agents apart.
    pub fn exited(&mut self) -> Vec<String> {
        let mut failures = Vec::new();
        let live_agents = self
            .agents
            .iter_mut()
            .filter(|a| !a.killed)
            .map(|a| &mut a.proc);
        for p in std::iter::once(&mut self.server)
            .chain(std::iter::once(&mut self.sim))
            .chain(self.faults.as_mut().map(|f| &mut f.proc))
            .chain(live_agents)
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

    /// The server's observations and the sim's tick now.
    pub async fn poll(&self) -> Polled {
        let health: Option<Health> =
            get_json(&self.client, &format!("{}/healthz", self.server_url)).await;
        let sim: Option<SimHealth> =
            get_json(&self.client, &format!("{}/healthz", self.sim_url)).await;
        Polled {
            observations: health.map(|h| h.observations),
            tick: sim.map(|h| h.tick),
        }
    }

    /// Turns the faults off (so that the final flush goes through), then
    /// stops every live agent, allowing each `grace` to flush and exit, and
    /// collects their summaries in agent order. A failure to turn the
    /// faults off is returned apart.
    pub async fn stop_agents(&mut self, grace: Duration) -> (Vec<AgentExit>, Option<String>) {
        let mut proxy_failure = None;
        if let Some(f) = &self.faults
            && let Err(e) = f.set(&self.client, &FaultConfig::NONE).await
        {
            proxy_failure = Some(format!("could not turn the fault proxy off: {e:#}"));
        }
        for a in self.live_agents() {
            a.proc.terminate();
        }
        let mut exits = Vec::new();
        for a in self.agents.iter_mut().filter(|a| !a.killed) {
            let (status, stdout) = a.proc.stop(grace).await;
            exits.push(AgentExit {
                name: a.proc.name.clone(),
                log: a.proc.log.clone(),
                status,
                summary: summary_line(&stdout),
            });
        }
        (exits, proxy_failure)
    }

    /// The fault proxy's setting and counters now (`None` without a proxy
    /// or when it does not answer).
    pub async fn faults_status(&self) -> Option<FaultsStatus> {
        self.faults.as_ref()?.status(&self.client).await.ok()
    }

    /// Stops the fault proxy, the sim and the server (in that order);
    /// returns the server's exit status (`None`: it had to be killed).
    pub async fn shutdown(mut self, server_grace: Duration) -> Option<std::process::ExitStatus> {
        if let Some(f) = &mut self.faults {
            let _ = f.proc.stop(Duration::from_secs(5)).await;
        }
        let _ = self.sim.stop(Duration::from_secs(5)).await;
        if let Some(path) = &self.socket {
            let _ = std::fs::remove_file(path);
        }
        self.server.stop(server_grace).await.0
    }
}

/// Spawns one of the run's binaries with its log in the run folder.
fn spawn(
    settings: &RunSettings,
    out: &Path,
    name: &str,
    program: &str,
    argv: &[String],
    log: &str,
) -> anyhow::Result<Proc> {
    let path = binary(settings.bin_dir.as_deref(), program);
    let cpus = settings.cpus.as_ref().map(|c| c.0.as_slice());
    Proc::spawn(name, &path, argv, out.join(log), cpus)
        .with_context(|| format!("build {program} with `cargo build --release`"))
}

async fn start_proxy(
    settings: &RunSettings,
    out: &Path,
    spec: &FaultConfig,
    server_addr: &str,
) -> anyhow::Result<FaultProxy> {
    FaultProxy::start(
        &binary(settings.bin_dir.as_deref(), "lcx-faults"),
        spec,
        server_addr,
        settings.seed,
        out.join("faults.log"),
        settings.cpus.as_ref().map(|c| c.0.as_slice()),
    )
    .await
}

/// The last JSON line an agent printed, read as its summary.
fn summary_line(stdout: &str) -> Result<Option<RunSummary>, String> {
    let Some(line) = stdout
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
    else {
        return Ok(None);
    };
    serde_json::from_str(line)
        .map(Some)
        .map_err(|e| e.to_string())
}

/// A short path in the temp folder: a socket path has at most 107 bytes, and
/// run folders can be deep. The sim removes it when it exits.
fn sim_socket_path() -> PathBuf {
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    std::env::temp_dir().join(format!("lcx-sim-{}-{n}.sock", std::process::id()))
}
