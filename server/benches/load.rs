//! Load benchmark: 64 concurrent clients on loopback send observation
//! batches to a real server (durable commits, SQLite `synchronous = FULL`)
//! and we report acknowledged requests/s and p50/p99 latency,
//! - over the first 1,000 observations (an empty complex), and
//! - after the complex holds 100,000 observations,
//!
//! so a slow-down as the complex grows shows as a ratio below 1.
//!
//! Run: `cargo bench -p lcx-server --bench load` (add `-- --quick` for a
//! short run). The server runs on its own 2-thread runtime in this process;
//! the clients share the same 2 cores, so the figures are a lower bound.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use lcx_proto::server_api::{Observation, ObservationAck, ObservationBatch};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CLIENTS: u64 = 64;
const TARGET_RPS: f64 = 5_000.0;

/// 3-8 neighbouring landmarks on a 55 x 22 grid, like one 15 m sensor
/// footprint on the default `grid-union` map.
fn observation(rng: &mut ChaCha8Rng) -> Vec<u32> {
    let k = rng.random_range(3..=8);
    let (cx, cy) = (rng.random_range(2..53i64), rng.random_range(1..21i64)); // 15 neighbours, all in the grid
    let mut ids = Vec::with_capacity(k);
    while ids.len() < k {
        let x = (cx + rng.random_range(-2..=2)).clamp(0, 54);
        let y = (cy + rng.random_range(-1..=1)).clamp(0, 21);
        let id = (y * 55 + x) as u32;
        if !ids.contains(&id) {
            ids.push(id);
        }
    }
    ids
}

struct Phase {
    name: &'static str,
    requests: u64,
    observations: u64,
    elapsed: Duration,
    latency: Histogram<u64>,
}

/// Runs `CLIENTS` clients until `total_requests` are acknowledged, each
/// request carrying `per_batch` observations.
async fn phase(
    name: &'static str,
    addr: &str,
    total_requests: u64,
    per_batch: u64,
    next_seq: &Arc<Vec<AtomicU64>>,
    replica_version: &Arc<Vec<AtomicU64>>,
) -> Phase {
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(128)
        .build()
        .unwrap();
    let remaining = Arc::new(AtomicU64::new(total_requests));
    let started = Instant::now();
    let mut tasks = Vec::new();
    for agent in 0..CLIENTS {
        let (client, remaining, next_seq) =
            (client.clone(), Arc::clone(&remaining), Arc::clone(next_seq));
        let replica_version = Arc::clone(replica_version);
        let url = format!("http://{addr}/v1/observations");
        tasks.push(tokio::spawn(async move {
            let mut rng = ChaCha8Rng::seed_from_u64(agent);
            let mut hist = Histogram::<u64>::new(3).unwrap();
            // Like a real agent, a client keeps its replica across phases, so
            // each answer carries only what it has not seen yet.
            let mut since = replica_version[agent as usize].load(Ordering::Relaxed);
            let mut batch_no = 0u64;
            while remaining
                .fetch_update(Ordering::AcqRel, Ordering::Acquire, |r| r.checked_sub(1))
                .is_ok()
            {
                let seq0 = next_seq[agent as usize].fetch_add(per_batch, Ordering::Relaxed);
                let batch = ObservationBatch {
                    agent,
                    batch: batch_no,
                    since,
                    observations: (seq0..seq0 + per_batch)
                        .map(|seq| Observation {
                            seq,
                            landmarks: observation(&mut rng),
                        })
                        .collect(),
                };
                batch_no += 1;
                let t = Instant::now();
                let ack: ObservationAck = client
                    .post(&url)
                    .json(&batch)
                    .send()
                    .await
                    .unwrap()
                    .json()
                    .await
                    .unwrap();
                hist.record(t.elapsed().as_micros() as u64).unwrap();
                assert_eq!(ack.accepted, per_batch);
                since = ack.version;
            }
            replica_version[agent as usize].store(since, Ordering::Relaxed);
            hist
        }));
    }
    let mut latency = Histogram::<u64>::new(3).unwrap();
    for t in tasks {
        latency.add(t.await.unwrap()).unwrap();
    }
    Phase {
        name,
        requests: total_requests,
        observations: total_requests * per_batch,
        elapsed: started.elapsed(),
        latency,
    }
}

fn report(p: &Phase) -> f64 {
    let rps = p.requests as f64 / p.elapsed.as_secs_f64();
    println!(
        "{:<44} {:>8} req {:>9.0} req/s {:>9.0} obs/s   p50 {:>6.2} ms   p99 {:>6.2} ms",
        p.name,
        p.requests,
        rps,
        p.observations as f64 / p.elapsed.as_secs_f64(),
        p.latency.value_at_quantile(0.5) as f64 / 1000.0,
        p.latency.value_at_quantile(0.99) as f64 / 1000.0,
    );
    rps
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let dir = tempfile::tempdir().unwrap();
    let config = lcx_server::Config {
        db_path: dir.path().join("load.db"),
    };

    let server_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let listener = server_rt
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = server_rt.spawn(lcx_server::run(listener, config, async {
        let _ = stop_rx.await;
    }));

    let client_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let next_seq: Arc<Vec<AtomicU64>> = Arc::new((0..CLIENTS).map(|_| AtomicU64::new(0)).collect());
    let versions: Arc<Vec<AtomicU64>> = Arc::new((0..CLIENTS).map(|_| AtomicU64::new(0)).collect());
    println!(
        "lcx-server load: {CLIENTS} clients on loopback, durable commits (WAL, synchronous=FULL)"
    );
    let fill_to: u64 = if quick { 20_000 } else { 100_000 };
    let measure: u64 = if quick { 5_000 } else { 20_000 };
    client_rt.block_on(async {
        let first = phase(
            "first 1,000 observations (1 obs/request)",
            &addr,
            1_000,
            1,
            &next_seq,
            &versions,
        )
        .await;
        let r_first = report(&first);
        let early = phase(
            "empty complex, 1 obs/request",
            &addr,
            measure,
            1,
            &next_seq,
            &versions,
        )
        .await;
        let r_early = report(&early);
        let so_far = 1_000 + measure;
        let fill = phase(
            "(fill, 100 obs/request)",
            &addr,
            (fill_to - so_far) / 100,
            100,
            &next_seq,
            &versions,
        )
        .await;
        report(&fill);
        let late = phase(
            if quick {
                "after 20,000 observations, 1 obs/request"
            } else {
                "after 100,000 observations, 1 obs/request"
            },
            &addr,
            measure,
            1,
            &next_seq,
            &versions,
        )
        .await;
        let r_late = report(&late);
        let batched = phase(
            "after that, 4 obs/request",
            &addr,
            measure,
            4,
            &next_seq,
            &versions,
        )
        .await;
        report(&batched);
        println!();
        println!("figure                                   target      measured");
        println!(
            "acknowledged requests/s (64 clients)     >= {TARGET_RPS:.0}    {:.0} {}",
            r_late.min(r_early),
            if r_late.min(r_early) >= TARGET_RPS {
                "ok"
            } else {
                "BELOW TARGET"
            }
        );
        println!(
            "rate after/before growth                 ~1.0        {:.2} (first 1,000: {:.0} req/s)",
            r_late / r_early,
            r_first
        );
    });
    stop_tx.send(()).unwrap();
    server_rt.block_on(server).unwrap().unwrap();
}
