//! Lockstep sim server on loopback, 4 agents (tokio tasks) acting as fast as
//! the server answers, once over HTTP (`POST /v1/act`, a reqwest client each,
//! keep-alive) and once over the act stream (`GET /v1/stream`, a WebSocket
//! each). Reports decision ticks per second (each tick = 4 agent decisions);
//! a fresh world for each transport.
//!
//! `cargo bench -p lcx-sim --bench lockstep_http [-- --secs 5]`

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use lcx_proto::sim_api::{ActRequest, ActResponse, RegisterRequest, RegisterResponse, STREAM_PATH};
use lcx_sim::server::{Clock, ServerConfig, SimServer};
use lcx_sim::{MapFile, ObstacleSpec, ScenarioConfig, WorldConfig};
use tokio_tungstenite::tungstenite::Message;

#[derive(Clone, Copy, PartialEq)]
enum Transport {
    Http,
    Stream,
}

/// A command that changes now and then (a turning robot).
fn action(n: u64) -> [f32; 3] {
    [1.0, 0.0, if n % 40 < 20 { 0.5 } else { -0.5 }]
}

async fn agent(base: String, transport: Transport, done: Arc<AtomicBool>) -> u64 {
    let c = reqwest::Client::new();
    let reg: RegisterResponse = c
        .post(format!("{base}/v1/register"))
        .json(&RegisterRequest::default())
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let i = reg.agent; // registration order is not task order
    let mut n = 0u64;
    match transport {
        Transport::Http => {
            while !done.load(Relaxed) {
                let r: ActResponse = c
                    .post(format!("{base}/v1/act"))
                    .json(&ActRequest::new(i, action(n)))
                    .send()
                    .await
                    .unwrap()
                    .json()
                    .await
                    .unwrap();
                n += 1;
                std::hint::black_box(r.tick);
            }
        }
        Transport::Stream => {
            let url = format!("{}{STREAM_PATH}", base.replace("http://", "ws://"));
            let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
            while !done.load(Relaxed) {
                ws.send(Message::text(
                    serde_json::to_string(&ActRequest::new(i, action(n))).unwrap(),
                ))
                .await
                .unwrap();
                let Some(Ok(Message::Text(t))) = ws.next().await else {
                    panic!("the stream ended")
                };
                let r: ActResponse = serde_json::from_str(t.as_str()).unwrap();
                n += 1;
                std::hint::black_box(r.tick);
            }
            let _ = ws.close(None).await;
        }
    }
    n
}

async fn measure(transport: Transport, secs: f64) -> (u64, f64, u64) {
    let map = MapFile::generate(&ScenarioConfig {
        seed: 3,
        obstacles: ObstacleSpec::Count(10),
        ..Default::default()
    })
    .unwrap();
    let server = SimServer::new(
        map,
        ServerConfig {
            clock: Clock::Lockstep,
            timeout: Duration::from_secs(2),
            max_agents: 4,
            world: WorldConfig::bounded(),
            ..Default::default()
        },
    );
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let h = tokio::spawn(lcx_sim::server::run(listener, server.clone(), async move {
        let _ = rx.await;
    }));
    let done = Arc::new(AtomicBool::new(false));
    let tasks: Vec<_> = (0..4)
        .map(|_| tokio::spawn(agent(base.clone(), transport, done.clone())))
        .collect();
    // let the four register and get going, then measure a window
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (t, tick0) = (Instant::now(), server.tick());
    tokio::time::sleep(Duration::from_secs_f64(secs)).await;
    let (el, ticks) = (t.elapsed().as_secs_f64(), server.tick() - tick0);
    done.store(true, Relaxed);
    let mut total = 0;
    for task in tasks {
        total += task.await.unwrap();
    }
    let _ = stop.send(());
    h.await.unwrap().unwrap();
    (ticks, el, total)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let secs: f64 = args
        .iter()
        .position(|a| a == "--secs")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(5.0);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        let mut rates = Vec::new();
        for (transport, name) in [(Transport::Http, "HTTP"), (Transport::Stream, "the act stream")] {
            let (ticks, el, total) = measure(transport, secs).await;
            let rate = ticks as f64 / el;
            rates.push(rate);
            println!("lockstep over {name}, 4 agents: {ticks} ticks in {el:.2} s = {rate:.0} ticks/s = {:.0} agent-decisions/s ({total} acts in all)", 4.0 * rate);
        }
        println!("=> stream / HTTP: {:.2}x ticks/s", rates[1] / rates[0]);
        println!("=> a 4-agent run of 1500 observations with one observation per agent every k decisions needs 375 k ticks: {:.1} s at k = 10 over the stream", 3750.0 / rates[1]);
    });
}
