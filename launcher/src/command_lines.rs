//! The command lines of a run's children, built in one place from typed
//! settings: each flag name appears once here, next to the value it carries,
//! so a renamed flag breaks one function, not a sweep.

use std::path::{Path, PathBuf};

use lcx_proto::agent_api::SimTransport;
use lcx_proto::preset::WorldPreset;
use lcx_proto::radio::RadioSettings;

use crate::settings::{Obstacles, RunSettings, Transport};

/// `lcx-server` on `listen` (`127.0.0.1:0` for an ephemeral port) with its
/// database at `db`, taking writes only with the agents' `tokens`.
pub fn server(db: &Path, listen: &str, tokens: &Path) -> Vec<String> {
    vec![
        "--listen".into(),
        listen.into(),
        "--db".into(),
        db.display().to_string(),
        "--tokens".into(),
        tokens.display().to_string(),
    ]
}

/// `lcx-faults` on an ephemeral loopback port in front of `upstream`
/// (`host:port`), its control API on another.
pub fn faults(upstream: &str, spec: &str, seed: u64) -> Vec<String> {
    vec![
        "--listen".into(),
        "127.0.0.1:0".into(),
        "--upstream".into(),
        upstream.into(),
        "--faults".into(),
        spec.into(),
        "--control".into(),
        "127.0.0.1:0".into(),
        "--seed".into(),
        seed.to_string(),
    ]
}

/// `--drive D --encoder E` for `lcx-sim serve`.
fn preset_args(preset: &WorldPreset) -> [String; 4] {
    [
        "--drive".into(),
        preset.drive.to_string(),
        "--encoder".into(),
        preset.encoder.to_string(),
    ]
}

/// What the sim and the agents of one run are told: the run's settings and
/// the sim's Unix socket, when the agents' act streams use one.
pub struct SimPlan<'a> {
    pub settings: &'a RunSettings,
    pub socket: Option<PathBuf>,
}

impl SimPlan<'_> {
    /// `lcx-sim serve ...`: as many start poses as agents, registrations
    /// for the spares too, tick 0 held until the first agents have
    /// registered, and registering and acting only with the agents' own
    /// `tokens` (the server's file: a token names its agent's id).
    pub fn sim_args(&self, tokens: &Path) -> Vec<String> {
        let s = self.settings;
        let agents = s.agents.to_string();
        let mut argv: Vec<String> = vec![
            "serve".into(),
            "--listen".into(),
            "127.0.0.1:0".into(),
            "--tokens".into(),
            tokens.display().to_string(),
            "--clock".into(),
            s.clock.to_string(),
            "--agents".into(),
            (s.agents + s.spare_agents).to_string(),
            "--wait-for".into(),
            agents.clone(),
            "--seed".into(),
            s.seed.to_string(),
            "--destroy".into(),
            s.destroy.to_string(),
            "--starts".into(),
            agents,
        ];
        match s.obstacles {
            Obstacles::Occupancy(o) => argv.extend(["--occupancy".into(), o.to_string()]),
            Obstacles::Count(n) => argv.extend(["--obstacles".into(), n.to_string()]),
        }
        if let Some(path) = &self.socket {
            argv.extend(["--socket".into(), path.display().to_string()]);
        }
        argv.extend(preset_args(&s.preset));
        if let Some(radio) = &s.radio {
            argv.extend(radio_args(radio));
            // the world itself ends at the tick limit, so every robot stops
            // at the same tick and a lockstep radio run ends as a function
            // of its seed
            if let Some(ticks) = s.ticks {
                argv.extend(["--max-ticks".into(), ticks.to_string()]);
            }
        }
        argv
    }

    /// `lcx-agent ...` for agent `i`: its name, its id `i`, the run's seed,
    /// and `tokens`, where it finds its own token (for the sim and the
    /// server).
    pub fn agent_args(
        &self,
        i: u32,
        sim_url: &str,
        server_url: &str,
        tokens: &Path,
    ) -> Vec<String> {
        let s = self.settings;
        let mut argv: Vec<String> = vec![
            "--tokens-file".into(),
            tokens.display().to_string(),
            "--sim".into(),
            sim_url.into(),
            "--server".into(),
            server_url.into(),
            "--policy".into(),
            s.policy.agent_arg(),
            // the token of id i makes the agent agent i in the sim too, so
            // its start pose and its draws go with its id whatever order
            // the agents register in
            "--agent-id".into(),
            i.to_string(),
            // the same for every agent: each adds its id
            "--seed".into(),
            (s.seed * 1000).to_string(),
            "--name".into(),
            format!("agent-{i}"),
        ];
        if s.stochastic {
            argv.push("--stochastic".into());
        }
        if s.no_hold {
            argv.push("--no-hold".into());
        }
        let transport = match s.sim_transport {
            Transport::Http if self.socket.is_none() => SimTransport::Http,
            Transport::Http | Transport::Ws | Transport::Unix => SimTransport::Ws,
        };
        argv.extend(["--sim-transport".into(), transport.to_string()]);
        if let Some(path) = &self.socket {
            argv.extend(["--sim-socket".into(), path.display().to_string()]);
        }
        argv
    }
}

/// `lcx-sim serve`'s radio flags for `radio`.
fn radio_args(radio: &RadioSettings) -> Vec<String> {
    let range = radio.range_m.map_or("inf".to_owned(), |r| r.to_string());
    vec![
        "--comms".into(),
        "radio".into(),
        "--radio-range".into(),
        range,
        "--radio-obstacle-factor".into(),
        radio.obstacle_factor.to_string(),
        "--radio-loss".into(),
        radio.loss.to_string(),
        "--radio-bytes-per-tick".into(),
        radio.bytes_per_tick.to_string(),
        // one word, so a negative X is not taken for a flag
        format!("--base={},{}", radio.base[0], radio.base[1]),
    ]
}

/// `lcx-agent` flags that make agent `i` write its team replica at exit
/// into `out` (radio mode).
pub fn team_out_args(out: &Path, i: u32) -> Vec<String> {
    vec![
        "--team-out".into(),
        out.join(format!("agent-{i}.team.json"))
            .display()
            .to_string(),
    ]
}

/// `lcx-agent` flags that make agent `i` log its observations into `out`
/// (`agent-N.jsonl`; radio mode, where they are what its team replica is
/// checked against).
pub fn observations_log_args(out: &Path, i: u32) -> Vec<String> {
    vec![
        "--observations-log".into(),
        out.join(format!("agent-{i}.jsonl")).display().to_string(),
    ]
}

/// `lcx-agent` flags that make agent `i` keep its records in `out`: its
/// observation log, its acknowledgements log, its replica at exit, and a
/// final flush of up to 30 s.
pub fn agent_record_args(out: &Path, i: u32) -> Vec<String> {
    vec![
        "--observations-log".into(),
        out.join(format!("agent-{i}.jsonl")).display().to_string(),
        "--acks-log".into(),
        out.join(format!("agent-{i}.acks.jsonl"))
            .display()
            .to_string(),
        "--replica-out".into(),
        out.join(format!("agent-{i}.replica.json"))
            .display()
            .to_string(),
        "--final-flush".into(),
        "30".into(),
    ]
}
