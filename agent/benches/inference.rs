//! Policy inference latency per decision for the paper-sized network
//! (models/test-policy.onnx: Conv 16@8x8/4, Conv 32@4x4/2, Dense 256, 2 x [256, Swish]).
//!
//! `cargo bench -p lcx-agent --bench inference` prints p50/p99 from a timed loop
//! (hdrhistogram over 20,000 single-observation calls, one intra-op thread;
//! the agent's pruned graph, and the whole graph for comparison),
//! then runs criterion on the same calls. Needs ONNX Runtime 1.31.1
//! (`scripts/setup-python.sh`). `LCX_BENCH_QUICK=1` shortens it.

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use criterion::Criterion;
use lcx_agent::policy::greedy::GreedyPolicy;
use lcx_agent::policy::onnx::{OnnxOptions, OnnxPolicy, Sampling};
use lcx_agent::policy::{ActionMask, Policy, Sensed};
use lcx_proto::sensor::{OBS_LEN, Scan, ScanBox, ScanLandmark, encode_into};

fn scan() -> Scan {
    let landmarks = (0..7)
        .map(|i| {
            let a = i as f32 * 0.9;
            ScanLandmark {
                id: i,
                x: 11.0 * a.cos(),
                y: 11.0 * a.sin(),
                in_sight: i % 3 != 0,
            }
        })
        .collect();
    Scan {
        landmarks,
        agents: vec![[6.0, -4.0]],
        agent_headings: vec![],
        obstacles: vec![
            ScanBox::from_world_aabb([4.0, 3.0], [30.0, 20.0], 0.8, 0.6),
            ScanBox::from_world_aabb([-20.0, -16.0], [20.0, -12.0], 1.0, 0.0),
        ],
    }
}

fn percentiles(name: &str, n: usize, mut f: impl FnMut()) {
    let mut h = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).unwrap();
    for _ in 0..n / 10 {
        f();
    }
    for _ in 0..n {
        let t = Instant::now();
        f();
        h.saturating_record(t.elapsed().as_nanos() as u64);
    }
    println!(
        "{name:<40} n={n:<6} p50 {:>8.1} us  p99 {:>8.1} us  mean {:>8.1} us  max {:>8.1} us",
        h.value_at_quantile(0.5) as f64 / 1e3,
        h.value_at_quantile(0.99) as f64 / 1e3,
        h.mean() / 1e3,
        h.max() as f64 / 1e3
    );
}

fn main() {
    let quick = std::env::var_os("LCX_BENCH_QUICK").is_some();
    let n = if quick { 2_000 } else { 20_000 };
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/test-policy.onnx");
    let load_with = |sampling, prune_graph| match OnnxPolicy::load(
        &model,
        &OnnxOptions {
            sampling,
            intra_threads: 1,
            prune_graph,
        },
    ) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("bench: {e}");
            std::process::exit(1);
        }
    };
    let load = |sampling| load_with(sampling, true);
    let mut det = load(Sampling::Deterministic);
    let mut sto = load(Sampling::Stochastic);
    let mut det_whole = load_with(Sampling::Deterministic, false);
    let scan = scan();
    let mut obs = Box::new([0.0f32; OBS_LEN]);
    encode_into(&scan, |id| id % 2 == 0, &mut obs[..]);
    let mask = ActionMask::default();

    println!("policy inference latency per decision (batch 1, 1 intra-op thread)");
    percentiles("encode (shared encoder)", n, || {
        encode_into(black_box(&scan), |id| id % 2 == 0, &mut obs[..]);
    });
    percentiles("onnx deterministic (infer)", n, || {
        black_box(det.infer(black_box(&obs), mask).unwrap());
    });
    percentiles("onnx stochastic (infer)", n, || {
        black_box(sto.infer(black_box(&obs), mask).unwrap());
    });
    percentiles("onnx deterministic, whole graph", n, || {
        black_box(det_whole.infer(black_box(&obs), mask).unwrap());
    });
    let mut obs2 = Box::new([0.0f32; OBS_LEN]);
    // two scans in turn: the policy reuses its answer for a grid equal to the
    // previous one, which would time that shortcut instead of a decision
    let mut moved = scan.clone();
    for l in &mut moved.landmarks {
        l.x += 2.0;
    }
    let scans = [scan.clone(), moved];
    let mut turn = 0;
    percentiles("decision: encode + onnx deterministic", n, || {
        turn ^= 1;
        encode_into(&scans[turn], |id| id % 2 == 0, &mut obs2[..]);
        let s = Sensed {
            obs: &obs2,
            scan: &scans[turn],
            undetected_in_sight: 2,
            elapsed: 1,
        };
        black_box(det.decide(&s, mask).unwrap());
    });
    let mut greedy = GreedyPolicy::new(0);
    percentiles("decision: encode + greedy", n, || {
        encode_into(&scan, |id| id % 2 == 0, &mut obs2[..]);
        let s = Sensed {
            obs: &obs2,
            scan: &scan,
            undetected_in_sight: 2,
            elapsed: 1,
        };
        black_box(greedy.decide(&s, mask).unwrap());
    });

    let mut c = Criterion::default()
        .configure_from_args()
        .warm_up_time(Duration::from_millis(if quick { 200 } else { 1000 }))
        .measurement_time(Duration::from_secs(if quick { 1 } else { 3 }));
    c.bench_function("onnx_deterministic_infer", |b| {
        b.iter(|| det.infer(black_box(&obs), mask).unwrap())
    });
    c.bench_function("onnx_stochastic_infer", |b| {
        b.iter(|| sto.infer(black_box(&obs), mask).unwrap())
    });
    c.final_summary();
}
