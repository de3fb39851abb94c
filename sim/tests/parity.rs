//! Parity: the same world state encoded (a) through the sim server's JSON
//! scan plus the agent-side encoder of the layout the sim announces, and
//! (b) by the batched environment, gives identical tensors; for both
//! presets (the paper's Unity drive with the GridSensor layout, and the
//! bounded drive with the `lcx` layout).
#![allow(clippy::needless_range_loop)]

use std::time::Duration;

use lcx_proto::preset::WorldPreset;
use lcx_proto::sensor::{OBS_LEN, Scan};
use lcx_proto::sim_api::{ActRequest, ActResponse, RegisterRequest, RegisterResponse};
use lcx_sim::server::{Clock, ServerConfig, SimServer};
use lcx_sim::{
    AgentAction, BatchedEnv, EnvConfig, MapFile, ObstacleSpec, ScenarioConfig, WorldConfig,
};

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn server_scan_plus_agent_encoder_equals_batched_env() {
    let presets = [WorldPreset::PAPER, WorldPreset::BOUNDED];
    for (preset, seed) in presets.into_iter().flat_map(|p| [(p, 3u64), (p, 17)]) {
        compare(preset, seed).await;
    }
}

/// Agents per world, and decisions compared.
const AGENTS: usize = 4;
const STEPS: usize = 60;

/// One preset and seed: the same map through the batched environment and
/// through a sim server on a port-0 socket, compared at every decision.
async fn compare(preset: WorldPreset, seed: u64) {
    let world = WorldConfig::with_preset(preset);
    let map = MapFile::generate(&ScenarioConfig {
        seed,
        obstacles: ObstacleSpec::Count(10),
        destroy: 0.2,
        ..Default::default()
    })
    .unwrap();
    let mut env = BatchedEnv::new(EnvConfig {
        worlds: 1,
        agents: AGENTS,
        world: world.clone(),
        ..Default::default()
    })
    .unwrap();
    env.reset_world_with_map(0, map.clone()).unwrap();

    let server = SimServer::new(
        map,
        ServerConfig {
            clock: Clock::Lockstep,
            timeout: Duration::from_secs(10),
            max_agents: AGENTS,
            world,
            ..Default::default()
        },
    );
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let h = tokio::spawn(lcx_sim::server::run(listener, server, async move {
        let _ = rx.await;
    }));
    let c = reqwest::Client::new();
    let mut scans = register_all(&c, &base, preset).await;
    let mut compared = 0;
    for step in 0..STEPS {
        compared += check(&env, &scans, preset, seed, step);
        let motion = motion(step);
        let acts: Vec<AgentAction> = (0..AGENTS)
            .map(|a| AgentAction {
                motion: motion[a],
                observe: (step + a) % 4 == 0,
            })
            .collect();
        env.step(&acts).unwrap();
        scans = act_all(&c, &base, &motion, step).await;
    }
    assert_eq!(compared, STEPS * AGENTS);
    // the run saw detected landmarks (channel 3) and obstacles
    assert!(env.complex(0).counts()[0] > 0);
    let _ = stop.send(());
    h.await.unwrap().unwrap();
}

/// Registers every agent over HTTP; their first scans. The sim announces
/// `preset`.
async fn register_all(c: &reqwest::Client, base: &str, preset: WorldPreset) -> Vec<Scan> {
    let mut scans = Vec::new();
    for _ in 0..AGENTS {
        let text = c
            .post(format!("{base}/v1/register"))
            .json(&RegisterRequest::default())
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        let r: RegisterResponse = serde_json::from_str(&text).unwrap();
        assert_eq!((r.drive, r.encoder), (preset.drive, preset.encoder));
        scans.push(r.scan);
    }
    scans
}

/// The agent-side encoding of each server scan against the env's tensor, and
/// the scans themselves; returns how many agents were compared.
fn check(env: &BatchedEnv, scans: &[Scan], preset: WorldPreset, seed: u64, step: usize) -> usize {
    let WorldPreset { drive, encoder } = preset;
    for a in 0..AGENTS {
        let mut agent_side = vec![0.0; OBS_LEN];
        encoder.encode_into(&scans[a], |id| env.detected(0, a, id), &mut agent_side);
        let env_side = &env.observations()[a * OBS_LEN..(a + 1) * OBS_LEN];
        assert_eq!(
            &scans[a],
            env.scan(0, a),
            "{drive} {encoder} seed {seed} step {step} agent {a}: scans differ"
        );
        assert!(
            agent_side.as_slice() == env_side,
            "{drive} {encoder} seed {seed} step {step} agent {a}: tensors differ"
        );
    }
    AGENTS
}

/// Every agent's motion at decision `step`.
fn motion(step: usize) -> Vec<[f32; 3]> {
    (0..AGENTS)
        .map(|a| {
            [
                1.0,
                ((step + a) % 5) as f32 * 0.5 - 1.0,
                if step % 20 < 10 { 0.7 } else { -0.4 },
            ]
        })
        .collect()
}

/// Every agent acts `motion` over HTTP, concurrently (lockstep answers once
/// all have); their next scans.
async fn act_all(c: &reqwest::Client, base: &str, motion: &[[f32; 3]], step: usize) -> Vec<Scan> {
    let futs = (0..AGENTS).map(|a| {
        let c = c.clone();
        let url = format!("{base}/v1/act");
        let body = ActRequest::new(a as u32, motion[a]);
        async move {
            c.post(url)
                .json(&body)
                .send()
                .await
                .unwrap()
                .text()
                .await
                .unwrap()
        }
    });
    let texts = futures_join_all(futs).await;
    texts
        .into_iter()
        .map(|t| {
            let r: ActResponse = serde_json::from_str(&t).unwrap();
            assert_eq!(r.tick, step as u64 + 1);
            r.scan
        })
        .collect()
}

async fn futures_join_all<F: std::future::Future<Output = String> + Send + 'static>(
    futs: impl Iterator<Item = F>,
) -> Vec<String> {
    let handles: Vec<_> = futs.map(tokio::spawn).collect();
    let mut out = Vec::new();
    for h in handles {
        out.push(h.await.unwrap());
    }
    out
}
