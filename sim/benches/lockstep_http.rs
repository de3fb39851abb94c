//! Lockstep sim server over HTTP on loopback: 4 agents (tokio tasks with
//! their own reqwest client, keep-alive) act as fast as the server answers.
//! Reports decision ticks per second (each tick = 4 agent decisions).
//!
//! `cargo bench -p lcx-sim --bench lockstep_http [-- --secs 5]`

use std::time::{Duration, Instant};

use lcx_proto::sim_api::{ActRequest, ActResponse, RegisterRequest, RegisterResponse};
use lcx_sim::server::{Clock, ServerConfig, SimServer};
use lcx_sim::{MapFile, ObstacleSpec, ScenarioConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let secs: f64 = args.iter().position(|a| a == "--secs").and_then(|i| args.get(i + 1)).and_then(|v| v.parse().ok()).unwrap_or(5.0);
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    rt.block_on(async move {
        let map = MapFile::generate(&ScenarioConfig { seed: 3, obstacles: ObstacleSpec::Count(10), ..Default::default() }).unwrap();
        let server = SimServer::new(map, ServerConfig { clock: Clock::Lockstep, timeout: Duration::from_secs(2), max_agents: 4, ..Default::default() });
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        let (stop, rx) = tokio::sync::oneshot::channel::<()>();
        let s2 = server.clone();
        let h = tokio::spawn(lcx_sim::server::run(listener, s2, async move {
            let _ = rx.await;
        }));
        let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let mut tasks = Vec::new();
        for _ in 0..4u32 {
            let base = base.clone();
            let done = done.clone();
            tasks.push(tokio::spawn(async move {
                let c = reqwest::Client::new();
                let reg: RegisterResponse = c.post(format!("{base}/v1/register")).json(&RegisterRequest::default()).send().await.unwrap().json().await.unwrap();
                let i = reg.agent; // registration order is not task order
                let mut n = 0u64;
                while !done.load(std::sync::atomic::Ordering::Relaxed) {
                    let a = [1.0, 0.0, if n % 40 < 20 { 0.5 } else { -0.5 }];
                    let r: ActResponse = c.post(format!("{base}/v1/act")).json(&ActRequest::new(i, a)).send().await.unwrap().json().await.unwrap();
                    n += 1;
                    std::hint::black_box(r.tick);
                }
                n
            }));
        }
        // let the four register and get going, then measure a window
        tokio::time::sleep(Duration::from_millis(300)).await;
        let (t, tick0) = (Instant::now(), server.tick());
        tokio::time::sleep(Duration::from_secs_f64(secs)).await;
        let (el, ticks) = (t.elapsed().as_secs_f64(), server.tick() - tick0);
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        let mut total = 0;
        for task in tasks {
            total += task.await.unwrap();
        }
        println!("lockstep over HTTP, 4 agents: {ticks} ticks in {el:.2} s = {:.0} ticks/s = {:.0} agent-decisions/s ({total} acts in all)", ticks as f64 / el, 4.0 * ticks as f64 / el);
        println!("=> a 4-agent run of 1500 observations with one observation per agent every k decisions needs 375 k ticks: {:.1} s at k = 10", 3750.0 / (ticks as f64 / el));
        let _ = stop.send(());
        h.await.unwrap().unwrap();
    });
}
