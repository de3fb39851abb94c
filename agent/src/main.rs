//! `lcx-agent`: one LCX robot process.

use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use lcx_agent::metrics::AgentMetrics;
use lcx_agent::policy::onnx::{OnnxOptions, Sampling};
use lcx_agent::policy::spec::PolicySpec;
use lcx_agent::runner::{self, RunConfig};
use lcx_proto::agent_api::SimTransport;
use lcx_proto::server_api::Health;
use tokio::sync::watch;

/// One LCX robot: registers with the sim, then scan -> encode -> policy -> act;
/// observations go to the server through an outbox that survives outages.
#[derive(Parser, Debug)]
#[command(name = "lcx-agent", version)]
struct Cli {
    /// Finish (final flush, summary line, exit 0) once the server holds this
    /// many observations, polling its `/healthz` every second: for runs with
    /// no launcher to stop the agents (`docker compose`).
    #[arg(long, env = "LCX_OBSERVATIONS")]
    until_observations: Option<u64>,
    /// Sim base URL.
    #[arg(long, env = "LCX_SIM", default_value = "http://127.0.0.1:7100")]
    sim: String,
    /// Server base URL.
    #[arg(long, env = "LCX_SERVER", default_value = "http://127.0.0.1:7700")]
    server: String,
    /// An ONNX model in the ML-Agents 2.0 layout (e.g. models/test-policy.onnx),
    /// `greedy`, or `lcca` (plans from the server's POST /v1/lcca/plan).
    #[arg(long, default_value = "greedy")]
    policy: PolicySpec,
    /// Use the sampled model outputs instead of the deterministic ones.
    #[arg(long)]
    stochastic: bool,
    /// Stop after this many decisions.
    #[arg(long)]
    max_decisions: Option<u64>,
    /// Serve Prometheus text on this address (GET /metrics), e.g. 127.0.0.1:9100.
    #[arg(long)]
    metrics_listen: Option<String>,
    /// Label sent to the sim.
    #[arg(long)]
    name: Option<String>,
    /// Agent id used with the server (default: the id the sim assigns). The
    /// server counts (agent id, seq) once, so two runs on one database need
    /// distinct ids (or a fresh database). With --tokens-file, this id's
    /// token is read at once and sent to the sim as well: a sim started
    /// with --tokens makes the agent the id its token names.
    #[arg(long)]
    agent_id: Option<u64>,
    /// This agent's token, for a server started with `--tokens` (better
    /// given by the environment than on the command line, where `ps` shows it).
    #[arg(long, env = "LCX_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// A tokens file (`<agent id> <token>` lines): this agent's token is
    /// the line of its id, read once the id is known.
    #[arg(long, env = "LCX_TOKENS_FILE", conflicts_with = "token")]
    tokens_file: Option<std::path::PathBuf>,
    /// Seed of the baselines' randomness: each agent draws from this plus
    /// its agent id, so agents started alike still differ.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Registration attempts before giving up.
    #[arg(long, default_value_t = 10)]
    register_attempts: u32,
    /// Lockstep: longest wait before each act for the server to answer
    /// this agent's exchanges (so a run is a function of its seed), seconds.
    #[arg(long, default_value_t = 1.0)]
    settle_limit: f64,
    /// Timeout of one sim request, seconds.
    #[arg(long, default_value_t = 10.0)]
    sim_timeout: f64,
    /// How long the sim may fail in a row mid-run before the agent gives up, seconds.
    #[arg(long, default_value_t = 30.0)]
    sim_give_up: f64,
    /// Timeout of one server request, seconds.
    #[arg(long, default_value_t = 2.0)]
    server_timeout: f64,
    /// Deadline of the final flush on exit, seconds.
    #[arg(long, default_value_t = 5.0)]
    final_flush: f64,
    /// Interval of the periodic metrics log line, seconds.
    #[arg(long, default_value_t = 10.0)]
    log_every: f64,
    /// Append every queued observation to this file as JSON lines
    /// {"agent","seq","landmarks"} (for checks across processes).
    #[arg(long)]
    observations_log: Option<std::path::PathBuf>,
    /// Append every acknowledgement from the server to this file as JSON
    /// lines {"agent","acked_through"}, each the moment it arrives.
    #[arg(long)]
    acks_log: Option<std::path::PathBuf>,
    /// Write the local replica to this file on exit (JSON: agent, version, simplices).
    #[arg(long)]
    replica_out: Option<std::path::PathBuf>,
    /// Decide at every tick, even where the policy could hold its command
    /// over several ticks in one sim request (LCCA segments, greedy wander).
    /// Same behaviour, many more requests: for comparisons and debugging.
    #[arg(long)]
    no_hold: bool,
    /// How acts travel to the sim: `ws` (one WebSocket kept open, GET
    /// /v1/stream) or `http` (a POST /v1/act per act).
    #[arg(long, default_value = "ws", value_parser = sim_transport_parser())]
    sim_transport: SimTransport,
    /// With `--sim-transport ws`: open the act stream on this Unix socket of
    /// the sim (`lcx-sim serve --socket PATH`) instead of its TCP port.
    #[arg(long)]
    sim_socket: Option<std::path::PathBuf>,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Run every node of the ONNX model, as the file has it, instead of a
    /// copy cut down to the outputs the agent reads (slower; for comparisons).
    #[arg(long)]
    full_graph: bool,
}

/// `ws` or `http`, listed in `--help` and parsed with [`SimTransport`]'s `FromStr`.
fn sim_transport_parser() -> impl clap::builder::TypedValueParser<Value = SimTransport> {
    use clap::builder::{PossibleValue, TypedValueParser};
    clap::builder::PossibleValuesParser::new(SimTransport::ALL.map(|t| {
        PossibleValue::new(t.as_str()).help(match t {
            SimTransport::Ws => {
                "`GET /v1/stream`, a WebSocket kept open for the run: no HTTP request per tick \
                 (about half the CPU of a lockstep tick went to HTTP)"
            }
            SimTransport::Http => "`POST /v1/act`, one request per act",
        })
    }))
    .try_map(|s| s.parse::<SimTransport>())
}

/// Polls the server's `/healthz` every second and asks for the stop once it
/// holds `target` observations (an unreachable server is asked again).
async fn stop_at_target(server: String, target: u64, stop: Arc<watch::Sender<bool>>) {
    let url = format!("{}/healthz", server.trim_end_matches('/'));
    let Ok(client) = reqwest::Client::builder()
        .timeout(Duration::from_secs(2))
        .build()
    else {
        tracing::error!("cannot build an HTTP client; --until-observations is ignored");
        return;
    };
    loop {
        tokio::time::sleep(Duration::from_secs(1)).await;
        let health = match client.get(&url).send().await {
            Ok(r) => r.json::<Health>().await.ok(),
            Err(_) => None,
        };
        if let Some(h) = health
            && h.observations >= target
        {
            tracing::info!(
                observations = h.observations,
                target,
                "the server holds the target; finishing with a final flush"
            );
            let _ = stop.send(true);
            return;
        }
    }
}

/// The summary line on stdout. A launcher that died took the pipe with it:
/// that is logged, not a panic.
fn print_summary_line(line: &str) {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    if let Err(e) = writeln!(out, "{line}").and_then(|()| out.flush()) {
        tracing::warn!(error = %e, "could not print the summary line (no one is reading stdout)");
    }
}

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s.max(0.001))
}

async fn real_main(cli: Cli) -> anyhow::Result<()> {
    let (policy, token) = load_policy(&cli)?;
    let policy_name = policy.name().to_string();
    let (stop_tx, stop_rx) = watch::channel(false);
    // held until the run ends, so the stop channel stays open
    let stop_tx = Arc::new(stop_tx);
    spawn_stoppers(&cli, &stop_tx);
    let metrics = Arc::new(AgentMetrics::new());
    if let Some(addr) = &cli.metrics_listen {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("cannot listen on {addr} for metrics"))?;
        tracing::info!(addr = %listener.local_addr()?, "serving /metrics");
        tokio::spawn(lcx_agent::metrics::serve(
            listener,
            metrics.clone(),
            policy_name.clone(),
            stop_rx.clone(),
        ));
    }
    let config = run_config(cli, token);
    match runner::run(config, policy, metrics, stop_rx).await {
        Ok(summary) => {
            print_summary_line(&serde_json::to_string(&summary)?);
            Ok(())
        }
        Err(e) => {
            if let runner::RunError::SimLost { summary, .. }
            | runner::RunError::ServerRefused { summary, .. } = &e
            {
                print_summary_line(&serde_json::to_string(summary)?);
            }
            Err(e.into())
        }
    }
}

/// The policy the flags name, and the token it and the uplink share (set
/// here from `--token`, or later from the tokens file).
fn load_policy(
    cli: &Cli,
) -> anyhow::Result<(
    Box<dyn lcx_agent::policy::Policy>,
    lcx_agent::auth::SharedToken,
)> {
    if let PolicySpec::Onnx(p) = &cli.policy
        && !p.is_file()
    {
        anyhow::bail!(
            "model file {} does not exist (pass an ONNX model in the ML-Agents 2.0 layout, or --policy greedy)",
            p.display()
        );
    }
    let options = OnnxOptions {
        sampling: if cli.stochastic {
            Sampling::Stochastic
        } else {
            Sampling::Deterministic
        },
        intra_threads: cli.threads,
        prune_graph: !cli.full_graph,
    };
    let token = lcx_agent::auth::SharedToken::default();
    if let Some(t) = &cli.token {
        lcx_common::tokens::check_token(t)
            .map_err(|problem| anyhow::anyhow!("--token / LCX_TOKEN: {problem}"))?;
        let _ = token.set(t.clone());
    }
    let policy = cli
        .policy
        .build_with_token(&options, cli.seed, Some(&cli.server), &token)
        .context("cannot load the policy")?;
    Ok((policy, token))
}

/// The tasks that end the run: a signal, and with `--until-observations`
/// the server reaching the target.
fn spawn_stoppers(cli: &Cli, stop_tx: &Arc<watch::Sender<bool>>) {
    let on_signal = Arc::clone(stop_tx);
    tokio::spawn(async move {
        lcx_common::shutdown::signal().await;
        tracing::info!("stop requested; finishing with a final flush");
        let _ = on_signal.send(true);
    });
    if let Some(target) = cli.until_observations {
        tokio::spawn(stop_at_target(
            cli.server.clone(),
            target,
            Arc::clone(stop_tx),
        ));
    }
}

/// The run's settings from the flags.
fn run_config(cli: Cli, token: lcx_agent::auth::SharedToken) -> RunConfig {
    let mut config = RunConfig::new(cli.sim, cli.server);
    config.name = cli.name;
    config.agent_id = cli.agent_id;
    config.token = token;
    config.tokens_file = cli.tokens_file;
    config.max_decisions = cli.max_decisions;
    config.register_attempts = cli.register_attempts;
    config.settle_limit = secs(cli.settle_limit);
    config.sim_timeout = secs(cli.sim_timeout);
    config.sim_give_up = secs(cli.sim_give_up);
    config.server_timeout = secs(cli.server_timeout);
    config.final_flush = secs(cli.final_flush);
    config.log_every = secs(cli.log_every);
    config.observations_log = cli.observations_log;
    config.acks_log = cli.acks_log;
    config.replica_out = cli.replica_out;
    config.holds = !cli.no_hold;
    config.sim_transport = cli.sim_transport;
    config.sim_socket = cli.sim_socket;
    config
}

fn main() -> ExitCode {
    lcx_common::logging::init();
    let cli = Cli::parse();
    // One thread: the loop, the act stream and the uplink take turns on it.
    // A multi-threaded runtime woke another thread for every sim answer
    // (about 12% more CPU per lockstep tick, measured on `lcx up`).
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("lcx-agent: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(real_main(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("lcx-agent: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
