//! `lcx-agent`: one LCX robot process. The flags are [`lcx_agent::cli`]'s.

use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use lcx_agent::cli::Cli;
use lcx_agent::metrics::AgentMetrics;
use lcx_agent::policy::onnx::{OnnxOptions, Sampling};
use lcx_agent::policy::spec::PolicySpec;
use lcx_agent::runner::{self, RunConfig};
use lcx_proto::server_api::Health;
use tokio::sync::watch;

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

/// The run's settings from the flags (each duration was checked when it
/// was parsed).
fn run_config(cli: Cli, token: lcx_agent::auth::SharedToken) -> RunConfig {
    let mut config = RunConfig::new(cli.sim, cli.server);
    config.name = cli.name;
    config.agent_id = cli.agent_id;
    config.token = token;
    config.tokens_file = cli.tokens_file;
    config.max_decisions = cli.max_decisions;
    config.register_attempts = cli.register_attempts;
    config.settle_limit = Duration::from_secs_f64(cli.settle_limit);
    config.sim_timeout = Duration::from_secs_f64(cli.sim_timeout);
    config.sim_give_up = Duration::from_secs_f64(cli.sim_give_up);
    config.server_timeout = Duration::from_secs_f64(cli.server_timeout);
    config.final_flush = Duration::from_secs_f64(cli.final_flush);
    config.log_every = Duration::from_secs_f64(cli.log_every);
    config.observations_log = cli.observations_log;
    config.acks_log = cli.acks_log;
    config.replica_out = cli.replica_out;
    config.team_out = cli.team_out;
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
