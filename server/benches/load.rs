//! Load benchmark: 64 concurrent clients on loopback send observation
//! batches to a real server (durable commits, SQLite `synchronous = FULL`)
//! and we report acknowledged requests/s and p50/p99 latency,
//! - over the first 1,000 observations (an empty complex), and
//! - after the complex holds 100,000 observations,
//!
//! so a slow-down as the complex grows shows as a ratio below 1.
//!
//! Then the same ingest with and without the Betti numbers (fresh servers
//! taking turns), as a with/without ratio measured in this one run.
//!
//! Run: `cargo bench -p lcx-server --bench load` (add `-- --quick` for a
//! short run, `-- --homology` for the with/without comparison only). The server runs on its own 2-thread runtime in this process;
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
                            tick: None,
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

/// A server on its own 2-thread runtime, on a fresh database.
struct RunningServer {
    runtime: tokio::runtime::Runtime,
    addr: String,
    stop: tokio::sync::oneshot::Sender<()>,
    handle: tokio::task::JoinHandle<Result<(), lcx_server::ServerError>>,
    _dir: tempfile::TempDir,
}

impl RunningServer {
    fn start(homology: bool) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let config = lcx_server::Config {
            db_path: dir.path().join("load.db"),
            homology,
            // 64 load clients and more: well below the connection limit
            ..lcx_server::Config::default()
        };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        let listener = runtime
            .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
            .unwrap();
        let addr = listener.local_addr().unwrap().to_string();
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let handle = runtime.spawn(lcx_server::run(listener, config, async {
            let _ = stop_rx.await;
        }));
        Self {
            runtime,
            addr,
            stop,
            handle,
            _dir: dir,
        }
    }

    fn stop(self) {
        self.stop.send(()).unwrap();
        self.runtime.block_on(self.handle).unwrap().unwrap();
    }
}

fn fresh_counters() -> (Arc<Vec<AtomicU64>>, Arc<Vec<AtomicU64>>) {
    (
        Arc::new((0..CLIENTS).map(|_| AtomicU64::new(0)).collect()),
        Arc::new((0..CLIENTS).map(|_| AtomicU64::new(0)).collect()),
    )
}

/// Ingest with and without the Betti numbers, on fresh servers taking
/// turns (on, off, on, off, ...), each filled to `fill_to` observations at
/// 100 per request and then measured at 1 per request. Medians per mode.
fn compare_homology(
    client_rt: &tokio::runtime::Runtime,
    rounds: usize,
    fill_to: u64,
    measure: u64,
) {
    println!();
    println!(
        "ingest with and without homology ({rounds} fresh servers each, alternating; medians)"
    );
    let mut results: [Vec<(f64, f64)>; 2] = Default::default();
    for round in 0..2 * rounds {
        let homology = round % 2 == 0;
        let server = RunningServer::start(homology);
        let (next_seq, versions) = fresh_counters();
        let (fill, late) = client_rt.block_on(async {
            let fill = phase(
                "fill",
                &server.addr,
                fill_to / 100,
                100,
                &next_seq,
                &versions,
            )
            .await;
            let late = phase("late", &server.addr, measure, 1, &next_seq, &versions).await;
            (fill, late)
        });
        server.stop();
        let fill_obs = fill.observations as f64 / fill.elapsed.as_secs_f64();
        let late_rps = late.requests as f64 / late.elapsed.as_secs_f64();
        results[usize::from(!homology)].push((fill_obs, late_rps));
    }
    let median = |xs: &mut Vec<f64>| {
        xs.sort_by(f64::total_cmp);
        xs[xs.len() / 2]
    };
    let mut figures = [[0.0; 2]; 2];
    for (mode, runs) in results.iter().enumerate() {
        figures[mode][0] = median(&mut runs.iter().map(|r| r.0).collect());
        figures[mode][1] = median(&mut runs.iter().map(|r| r.1).collect());
    }
    println!("figure                                        with      without   with/without");
    println!(
        "fill to {fill_to} obs, 100 obs/request (obs/s)  {:>9.0} {:>9.0}   {:.3}",
        figures[0][0],
        figures[1][0],
        figures[0][0] / figures[1][0]
    );
    println!(
        "then 1 obs/request (req/s)                  {:>9.0} {:>9.0}   {:.3}",
        figures[0][1],
        figures[1][1],
        figures[0][1] / figures[1][1]
    );
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let only_homology = std::env::args().any(|a| a == "--homology");
    let server = RunningServer::start(true);
    let addr = server.addr.clone();

    let client_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (next_seq, versions) = fresh_counters();
    let fill_to: u64 = if quick { 20_000 } else { 100_000 };
    let measure: u64 = if quick { 5_000 } else { 20_000 };
    if only_homology {
        server.stop();
        compare_homology(&client_rt, if quick { 1 } else { 3 }, fill_to, measure);
        return;
    }
    println!(
        "lcx-server load: {CLIENTS} clients on loopback, durable commits (WAL, synchronous=FULL)"
    );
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
    server.stop();
    compare_homology(&client_rt, if quick { 1 } else { 3 }, fill_to, measure);
}
