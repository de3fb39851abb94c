//! What keeping the Betti numbers current costs the complex's ingest.
//!
//! The same observation stream is inserted into a complex with homology and
//! one without, alternately, several rounds; the report is the median time
//! per observation of each and their ratio, measured in this one run (the
//! machine is shared, so absolute figures vary; the ratio is the figure).
//!
//! Two streams: observations of 3-8 neighbouring landmarks on a 55 x 22 grid
//! (like `complex_insert`: one 15 m sensor footprint on the default map), and
//! the same on a grid with rectangular holes punched in it, so that the
//! reductions meet real 1-cycles. Sizes: 1,500 observations (one `lcx up`
//! run) and 100,000.
//!
//! Run: `cargo bench -p lcx-proto --bench homology` (`-- --quick`: 3 rounds
//! and 20,000 instead of 100,000).

use std::time::{Duration, Instant};

use lcx_proto::LandmarkComplex;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const COLS: i64 = 55;
const ROWS: i64 = 22;

/// True where a landmark may stand: everywhere, or outside three holes.
fn open(x: i64, y: i64, holes: bool) -> bool {
    !holes
        || !((10..16).contains(&x) && (6..14).contains(&y)
            || (30..34).contains(&x) && (4..9).contains(&y)
            || (40..48).contains(&x) && (12..18).contains(&y))
}

fn observations(n: usize, holes: bool, seed: u64) -> Vec<Vec<u32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let k = rng.random_range(3..=8);
        let (cx, cy) = (rng.random_range(2..COLS - 2), rng.random_range(1..ROWS - 1));
        let mut ids = Vec::with_capacity(k);
        for _ in 0..64 {
            if ids.len() == k {
                break;
            }
            let x = (cx + rng.random_range(-2..=2)).clamp(0, COLS - 1);
            let y = (cy + rng.random_range(-1..=1)).clamp(0, ROWS - 1);
            let id = (y * COLS + x) as u32;
            if open(x, y, holes) && !ids.contains(&id) {
                ids.push(id);
            }
        }
        out.push(ids);
    }
    out
}

fn insert_all(obs: &[Vec<u32>], homology: bool) -> (Duration, LandmarkComplex) {
    let mut complex = if homology {
        LandmarkComplex::new()
    } else {
        LandmarkComplex::without_homology()
    };
    let started = Instant::now();
    for o in obs {
        complex.insert_observation(o).unwrap();
    }
    (started.elapsed(), complex)
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let rounds = if quick { 3 } else { 7 };
    let large = if quick { 20_000 } else { 100_000 };
    println!(
        "homology cost at ingest: median of {rounds} alternating rounds, same stream with and without"
    );
    println!(
        "{:<10} {:>12} {:>9} {:>9} {:>7} {:>7} {:>13} {:>13} {:>7} {:>13}",
        "map",
        "observations",
        "simplices",
        "additions",
        "b0",
        "b1",
        "with ns/obs",
        "without ns/obs",
        "ratio",
        "extra ns/obs"
    );
    for holes in [false, true] {
        for n in [1_500usize, large] {
            let obs = observations(n, holes, 7);
            let (mut with, mut without) = (Vec::new(), Vec::new());
            let mut last = None;
            for _ in 0..rounds {
                let (t, c) = insert_all(&obs, true);
                with.push(t.as_secs_f64() * 1e9 / n as f64);
                last = Some(c);
                let (t, _) = insert_all(&obs, false);
                without.push(t.as_secs_f64() * 1e9 / n as f64);
            }
            let c = last.expect("at least one round");
            let b = c.betti().expect("tracked");
            let (w, wo) = (median(with), median(without));
            println!(
                "{:<10} {:>12} {:>9} {:>9} {:>7} {:>7} {:>13.0} {:>13.0} {:>7.2} {:>13.0}",
                if holes { "holes" } else { "full grid" },
                n,
                c.version(),
                c.homology_column_additions().unwrap_or(0),
                b.b0,
                b.b1,
                w,
                wo,
                w / wo,
                w - wo
            );
        }
    }
}
