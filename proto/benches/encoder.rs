//! One encoding per layout: the `lcx` layout against ML-Agents' GridSensor
//! (`gridsensor`), on the same scans. The training environment calls the
//! encoder for every agent at every decision, about 100,000 times a second.
//!
//! Two scans, both taken in the body frame of an agent turned 0.7 rad at
//! (100, 50) on a default-like map (landmarks on the `grid-union` grids of
//! steps 20, 23 and 15 m, one 60 x 30 m obstacle, one outer wall): `15m`
//! holds what the sim sends for the `lcx` layout (everything within 15 m), `22m` what the
//! GridSensor layout needs (everything within `GRID_SCAN_RANGE`).
//!
//! Run: `cargo bench -p lcx-proto --bench encoder`.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use lcx_proto::grid_sensor::{EncoderLayout, GRID_SCAN_RANGE};
use lcx_proto::sensor::{OBS_LEN, SENSOR_RANGE, Scan, ScanBox, ScanLandmark};

fn scan(range: f32) -> Scan {
    let (px, py, theta) = (100.0f32, 50.0f32, 0.7f32);
    let (s, c) = theta.sin_cos();
    let body = |x: f32, y: f32| {
        let (dx, dy) = (x - px, y - py);
        [c * dx + s * dy, -s * dx + c * dy]
    };
    let mut landmarks = Vec::new();
    let mut id = 0;
    for step in [20.0f32, 23.0, 15.0] {
        for i in -10..=10 {
            for j in -10..=10 {
                let (x, y) = (px + i as f32 * step + 3.0, py + j as f32 * step - 7.0);
                let [bx, by] = body(x, y);
                id += 1;
                if (bx * bx + by * by).sqrt() <= range {
                    landmarks.push(ScanLandmark {
                        id,
                        x: bx,
                        y: by,
                        in_sight: true,
                    });
                }
            }
        }
    }
    let boxes = [
        ([104.0f32, 58.0f32], [164.0f32, 88.0f32], false),
        ([60.0, 65.0], [300.0, 75.0], true),
    ];
    let obstacles = boxes
        .iter()
        .map(|&(lo, hi, wall)| {
            ScanBox::from_world_aabb([lo[0] - px, lo[1] - py], [hi[0] - px, hi[1] - py], c, s)
                .with_wall(wall)
        })
        .collect();
    Scan {
        landmarks,
        agents: vec![body(108.0, 41.0)],
        agent_headings: vec![],
        obstacles,
    }
}

fn bench_layouts(cr: &mut Criterion) {
    let mut group = cr.benchmark_group("encode");
    let mut out = vec![0.0f32; OBS_LEN];
    for (name, range) in [("15m", SENSOR_RANGE), ("22m", GRID_SCAN_RANGE)] {
        let scan = scan(range);
        for layout in EncoderLayout::ALL {
            group.bench_with_input(BenchmarkId::new(layout.name(), name), &scan, |b, scan| {
                b.iter(|| {
                    layout.encode_into(scan, |id| id % 3 == 1, &mut out);
                    std::hint::black_box(&out);
                })
            });
        }
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = bench_layouts
}
criterion_main!(benches);
