//! Inserts per second for observations of 3-8 landmarks drawn from a
//! realistic map: landmarks on a 1,199-point grid like the default
//! `grid-union` map, each observation a cluster of neighbours (what a 15 m
//! sensor sees), so most faces repeat as the complex fills up.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use lcx_proto::LandmarkComplex;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Observations of 3-8 neighbouring landmarks on a 55 x 22 grid (1,210 ids).
fn realistic_observations(n: usize, seed: u64) -> Vec<Vec<u32>> {
    const COLS: i64 = 55;
    const ROWS: i64 = 22;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let k = rng.random_range(3..=8);
            let (cx, cy) = (rng.random_range(2..COLS - 2), rng.random_range(1..ROWS - 1)); // 15 neighbours, all in the grid
            let mut ids = Vec::with_capacity(k);
            while ids.len() < k {
                let x = (cx + rng.random_range(-2..=2)).clamp(0, COLS - 1);
                let y = (cy + rng.random_range(-1..=1)).clamp(0, ROWS - 1);
                let id = (y * COLS + x) as u32;
                if !ids.contains(&id) {
                    ids.push(id);
                }
            }
            ids
        })
        .collect()
}

fn bench_insert(c: &mut Criterion) {
    let mut group = c.benchmark_group("complex_insert");
    for &n in &[1_000usize, 100_000] {
        let obs = realistic_observations(n, 7);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("observations", n), &obs, |b, obs| {
            b.iter(|| {
                let mut complex = LandmarkComplex::new();
                for o in obs {
                    complex.insert_observation(o).unwrap();
                }
                complex.version()
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(5));
    targets = bench_insert
}
criterion_main!(benches);
