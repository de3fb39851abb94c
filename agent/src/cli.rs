//! The `lcx-agent` command line: clap's [`Cli`], every numeric flag (and
//! the environment variable standing in for it) checked where it is parsed
//! ([`ranges`]), with its range in `--help`.

use lcx_proto::agent_api::SimTransport;

use crate::policy::spec::PolicySpec;

pub mod ranges;

/// One LCX robot: registers with the sim, then scan -> encode -> policy -> act;
/// observations go to the server through an outbox that survives outages.
#[derive(clap::Parser, Debug)]
#[command(name = "lcx-agent", version)]
pub struct Cli {
    /// Finish (final flush, summary line, exit 0) once the server holds this
    /// many observations, polling its `/healthz` every second: for runs with
    /// no launcher to stop the agents (`docker compose`). 1 or more.
    #[arg(long, env = "LCX_OBSERVATIONS", allow_negative_numbers = true, value_parser = ranges::at_least_one)]
    pub until_observations: Option<u64>,
    /// Sim base URL.
    #[arg(long, env = "LCX_SIM", default_value = "http://127.0.0.1:7100")]
    pub sim: String,
    /// Server base URL.
    #[arg(long, env = "LCX_SERVER", default_value = "http://127.0.0.1:7700")]
    pub server: String,
    /// An ONNX model in the ML-Agents 2.0 layout (e.g. models/test-policy.onnx),
    /// `greedy`, or `lcca` (plans from the server's POST /v1/lcca/plan).
    #[arg(long, default_value = "greedy")]
    pub policy: PolicySpec,
    /// Use the sampled model outputs instead of the deterministic ones.
    #[arg(long)]
    pub stochastic: bool,
    /// Stop after this many decisions (1 or more).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::at_least_one)]
    pub max_decisions: Option<u64>,
    /// Serve Prometheus text on this address (GET /metrics), e.g. 127.0.0.1:9100.
    #[arg(long)]
    pub metrics_listen: Option<String>,
    /// Label sent to the sim.
    #[arg(long)]
    pub name: Option<String>,
    /// Agent id used with the server (default: the id the sim assigns). The
    /// server counts (agent id, seq) once, so two runs on one database need
    /// distinct ids (or a fresh database). With --tokens-file, this id's
    /// token is read at once and sent to the sim as well: a sim started
    /// with --tokens makes the agent the id its token names. 0 to
    /// 9223372036854775807 (the ids the server stores).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::agent_id)]
    pub agent_id: Option<u64>,
    /// This agent's token, for a server started with `--tokens` (better
    /// given by the environment than on the command line, where `ps` shows it).
    #[arg(long, env = "LCX_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// A tokens file (`<agent id> <token>` lines): this agent's token is
    /// the line of its id, read once the id is known.
    #[arg(long, env = "LCX_TOKENS_FILE", conflicts_with = "token")]
    pub tokens_file: Option<std::path::PathBuf>,
    /// Seed of the baselines' randomness: each agent draws from this plus
    /// its agent id, so agents started alike still differ. 0 to
    /// 18446744073709551615.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = ranges::seed)]
    pub seed: u64,
    /// Registration attempts before giving up, 1 to 10000.
    #[arg(long, default_value_t = 10, allow_negative_numbers = true, value_parser = ranges::register_attempts)]
    pub register_attempts: u32,
    /// Lockstep: longest wait before each act for the server to answer
    /// this agent's exchanges (so a run is a function of its seed), seconds
    /// in [0, 86400]; 0 = no wait.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true, value_parser = ranges::seconds_or_none)]
    pub settle_limit: f64,
    /// Timeout of one sim request, seconds in (0, 86400].
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub sim_timeout: f64,
    /// How long the sim may fail in a row mid-run before the agent gives up,
    /// seconds in (0, 86400].
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub sim_give_up: f64,
    /// Timeout of one server request, seconds in (0, 86400].
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub server_timeout: f64,
    /// Deadline of the final flush on exit, seconds in [0, 86400]; 0 = exit
    /// without waiting for the server's acknowledgements.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true, value_parser = ranges::seconds_or_none)]
    pub final_flush: f64,
    /// Interval of the periodic metrics log line, seconds in (0, 86400].
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub log_every: f64,
    /// Append every queued observation to this file as JSON lines
    /// {"agent","seq","landmarks"} (for checks across processes).
    #[arg(long)]
    pub observations_log: Option<std::path::PathBuf>,
    /// Append every acknowledgement from the server to this file as JSON
    /// lines {"agent","acked_through"}, each the moment it arrives.
    #[arg(long)]
    pub acks_log: Option<std::path::PathBuf>,
    /// Write the local replica to this file on exit (JSON: agent, version, simplices).
    #[arg(long)]
    pub replica_out: Option<std::path::PathBuf>,
    /// In a world served with `--comms radio`: write the team replica (every
    /// observation this robot holds, its own and its peers', with their
    /// simplex counts) to this file on exit (JSON).
    #[arg(long)]
    pub team_out: Option<std::path::PathBuf>,
    /// Decide at every tick, even where the policy could hold its command
    /// over several ticks in one sim request (LCCA segments, greedy wander).
    /// Same behaviour, many more requests: for comparisons and debugging.
    #[arg(long)]
    pub no_hold: bool,
    /// How acts travel to the sim: `ws` (one WebSocket kept open, GET
    /// /v1/stream) or `http` (a POST /v1/act per act).
    #[arg(long, default_value = "ws", value_parser = sim_transport_parser())]
    pub sim_transport: SimTransport,
    /// With `--sim-transport ws`: open the act stream on this Unix socket of
    /// the sim (`lcx-sim serve --socket PATH`) instead of its TCP port.
    #[arg(long)]
    pub sim_socket: Option<std::path::PathBuf>,
    /// ONNX Runtime intra-op threads, 1 to 256.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true, value_parser = ranges::threads)]
    pub threads: usize,
    /// Run every node of the ONNX model, as the file has it, instead of a
    /// copy cut down to the outputs the agent reads (slower; for comparisons).
    #[arg(long)]
    pub full_graph: bool,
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
