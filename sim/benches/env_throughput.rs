//! Batched-environment throughput: agent-decisions per second (4 agents per
//! world, 10 obstacles, grid-union landmarks, the bounded world preset,
//! encoding included), single thread and all cores (rayon across worlds).
//!
//! `cargo bench -p lcx-sim --bench env_throughput [-- --worlds 64 --secs 5 --solver-iterations 4]`

use std::time::{Duration, Instant};

use lcx_sim::{AgentAction, BatchedEnv, EnvConfig, ObstacleSpec, ScenarioConfig, WorldConfig};

fn arg<T: std::str::FromStr>(name: &str, default: T) -> T {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// CPU seconds used by this process so far (utime + stime from
/// /proc/self/stat, clock ticks of 1/100 s), so figures can be given per
/// CPU-second as well as per wall second on a shared machine.
fn cpu_secs() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    // fields after the command: state is f[0]; utime is field 14 overall -> f[11], stime f[12]
    let ut: f64 = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
    let st: f64 = f.get(12).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
    (ut + st) / 100.0
}

fn run(
    worlds: usize,
    threads: usize,
    iters: usize,
    shortcut: bool,
    secs: f64,
    profile: bool,
) -> f64 {
    let cfg = EnvConfig {
        worlds,
        agents: 4,
        scenario: ScenarioConfig {
            obstacles: ObstacleSpec::Count(10),
            destroy: 0.2,
            ..Default::default()
        },
        world: WorldConfig {
            solver_iterations: iters,
            free_space_shortcut: shortcut,
            ..WorldConfig::bounded()
        },
        threads,
        ..Default::default()
    };
    let mut env = BatchedEnv::new(cfg).unwrap();
    env.reset(42).unwrap();
    let n = worlds * 4;
    // a fixed pseudo-random policy: drive, turn, observe every 8th decision
    let mut state = 0x1234_5678_u64;
    let mut rnd = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    };
    let mut acts: Vec<AgentAction> = (0..n).map(|_| AgentAction::default()).collect();
    let mut steps = 0u64;
    let mut phys = Duration::ZERO;
    let start = Instant::now();
    let cpu0 = cpu_secs();
    while start.elapsed().as_secs_f64() < secs {
        if steps.is_multiple_of(10) {
            for a in acts.iter_mut() {
                a.motion = [rnd().abs(), rnd() * 0.3, rnd()];
            }
        }
        for (i, a) in acts.iter_mut().enumerate() {
            a.observe = (steps as usize + i).is_multiple_of(8);
        }
        let t = Instant::now();
        env.step(&acts).unwrap();
        phys += t.elapsed();
        steps += 1;
        std::hint::black_box(env.observations());
    }
    let el = start.elapsed().as_secs_f64();
    let cpu = cpu_secs() - cpu0;
    let rate = (steps * n as u64) as f64 / el;
    println!(
        "    {} agent-decisions in {el:.2} s wall, {cpu:.2} s CPU: {:.0} per CPU-second",
        steps * n as u64,
        (steps * n as u64) as f64 / cpu
    );
    if profile {
        let info = env.info(0);
        let (mut d, mut f) = (0u64, 0u64);
        for w in 0..worlds {
            let (a, b) = env.world(w).decision_counts();
            d += a;
            f += b;
        }
        println!(
            "    (world 0: {} obs, counts {:?}, {} collisions; step() took {:.1}% of the time; {:.1}% of decisions took the free-space shortcut)",
            info.observations,
            info.counts,
            info.collisions,
            100.0 * phys.as_secs_f64() / el,
            100.0 * f as f64 / d.max(1) as f64
        );
    }
    rate
}

fn main() {
    let worlds = arg("--worlds", 64usize);
    let secs = arg("--secs", 5.0f64);
    let iters = arg("--solver-iterations", 4usize);
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    println!(
        "load average before: {}",
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
    );
    println!(
        "batched env: {worlds} worlds x 4 agents, 10 obstacles, p_l 0.2, grid-union B={{20,23,15}}, encoding included, solver iterations {iters}"
    );
    for shortcut in [true, false] {
        let label = if shortcut {
            "free-space shortcut on (default)"
        } else {
            "rapier every physics step"
        };
        let single = run(worlds, 1, iters, shortcut, secs, true);
        println!(
            "[{label}] single thread: {single:.0} agent-decisions/s ({:.0} world-decisions/s)",
            single / 4.0
        );
        let all = run(worlds, 0, iters, shortcut, secs, false);
        println!(
            "[{label}] all cores ({cores}): {all:.0} agent-decisions/s ({:.0} world-decisions/s)",
            all / 4.0
        );
    }
    profile(iters, secs);
}

/// One thread: a rapier physics step alone, then a scan plus its encoding
/// alone, on a map of the bench's kind.
fn profile(iters: usize, secs: f64) {
    let cfg = EnvConfig {
        worlds: 1,
        agents: 4,
        scenario: ScenarioConfig {
            obstacles: ObstacleSpec::Count(10),
            destroy: 0.2,
            ..Default::default()
        },
        world: WorldConfig {
            solver_iterations: iters,
            ..WorldConfig::bounded()
        },
        ..Default::default()
    };
    let env = BatchedEnv::new(cfg).unwrap();
    let mut w = lcx_sim::World::new(
        env.world(0).map().clone(),
        WorldConfig {
            solver_iterations: iters,
            free_space_shortcut: false,
            ..WorldConfig::bounded()
        },
    );
    w.add_start_agents(4);
    for k in 0..4 {
        w.set_action(k, [1.0, 0.2, 0.3]);
    }
    let t = Instant::now();
    let mut k = 0u64;
    while t.elapsed().as_secs_f64() < secs.min(2.0) {
        w.physics_step();
        k += 1;
    }
    let per_step = t.elapsed().as_secs_f64() / k as f64;
    let mut scan = lcx_proto::sensor::Scan::default();
    let mut out = vec![0.0f32; lcx_proto::sensor::OBS_LEN];
    let t = Instant::now();
    let mut j = 0u64;
    while t.elapsed().as_secs_f64() < secs.min(2.0) {
        w.scan_into((j % 4) as usize, &mut scan);
        lcx_proto::sensor::encode_into(&scan, |id| id % 2 == 0, &mut out);
        std::hint::black_box(&out);
        j += 1;
    }
    let per_enc = t.elapsed().as_secs_f64() / j as f64;
    println!(
        "profile (one thread): rapier physics step {:.2} us (x5 per decision = {:.2} us per world-decision), scan+encode {:.2} us per agent",
        per_step * 1e6,
        5.0 * per_step * 1e6,
        per_enc * 1e6
    );
}
