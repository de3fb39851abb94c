//! The agent's pruned ONNX Runtime session against PyTorch: the observations
//! of `tests/fixtures/onnx-parity.json` (recorded from the sim, both
//! presets, some with "observe" masked) give, for the shipped policies and
//! the test model, the deterministic actions PyTorch computed from each
//! model's weights: continuous within the fixture's tolerance, discrete
//! exactly. `train/tests/test_agent_parity.py` makes the fixture and checks
//! that it is PyTorch's answer. Needs ONNX Runtime (see `policy_onnx.rs`).

mod common;

use lcx_agent::policy::ActionMask;
use lcx_agent::policy::onnx::{OnnxOptions, OnnxPolicy};
use lcx_proto::sensor::OBS_LEN;
use serde::Deserialize;

#[derive(Deserialize)]
struct Fixture {
    shape: Vec<usize>,
    tolerance: f32,
    /// Per observation: its non-zero cells, `[index, value]`.
    observations: Vec<Vec<(usize, f32)>>,
    /// Per observation: `[1, observe allowed]`.
    masks: Vec<[u8; 2]>,
    models: std::collections::BTreeMap<String, Answers>,
}

#[derive(Deserialize)]
struct Answers {
    continuous: Vec<[f32; 3]>,
    discrete: Vec<u8>,
}

fn fixture() -> Fixture {
    let path = common::models_dir().join("../tests/fixtures/onnx-parity.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).expect("the fixture parses")
}

fn grid(cells: &[(usize, f32)]) -> Box<[f32; OBS_LEN]> {
    let mut obs = Box::new([0.0f32; OBS_LEN]);
    for &(i, v) in cells {
        obs[i] = v;
    }
    obs
}

/// Every row of `name` through the agent's default (pruned, deterministic)
/// session; returns the largest continuous difference.
fn check(fx: &Fixture, name: &str) -> f32 {
    let want = &fx.models[name];
    let mut policy = OnnxPolicy::load(common::models_dir().join(name), &OnnxOptions::default())
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    assert!(
        policy.is_pruned(),
        "{name}: the agent did not prune the graph"
    );
    let mut worst = 0.0f32;
    for (row, cells) in fx.observations.iter().enumerate() {
        let mask = ActionMask {
            observe_allowed: fx.masks[row][1] == 1,
        };
        let got = policy.infer(&grid(cells), mask).unwrap();
        let [f, r, t] = want.continuous[row];
        for (x, y) in [(got.forward, f), (got.right, r), (got.rotate, t)] {
            let d = (x - y).abs();
            worst = worst.max(d);
            assert!(
                d <= fx.tolerance,
                "{name} row {row}: agent {got:?}, PyTorch {:?} (tolerance {})",
                want.continuous[row],
                fx.tolerance
            );
        }
        assert_eq!(
            got.observe,
            want.discrete[row] == 1,
            "{name} row {row}: agent observe {}, PyTorch {}",
            got.observe,
            want.discrete[row]
        );
    }
    worst
}

#[test]
fn the_agent_acts_as_pytorch_on_the_recorded_observations() {
    let fx = fixture();
    assert_eq!(fx.shape.iter().product::<usize>(), OBS_LEN);
    assert!(fx.observations.len() >= 20, "a fixture of a few rows");
    for name in ["policy.onnx", "policy-bounded.onnx", "test-policy.onnx"] {
        assert_eq!(fx.models[name].continuous.len(), fx.observations.len());
        let worst = check(&fx, name);
        println!(
            "{name}: {} rows, largest continuous difference {worst:e}",
            fx.observations.len()
        );
    }
}
