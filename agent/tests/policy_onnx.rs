//! The ONNX policy against the committed ML-Agents-format test models.
//! Needs ONNX Runtime 1.31.1: run `scripts/setup-python.sh` first (or set
//! ORT_DYLIB_PATH). Without it these tests fail with the agent's own message.

mod common;

use lcx_agent::policy::onnx::{OnnxOptions, OnnxPolicy, Sampling};
use lcx_agent::policy::onnx_layout::ModelError;
use lcx_agent::policy::{ActionMask, Policy, Sensed};
use lcx_proto::sensor::Scan;
use lcx_proto::sensor::{CH_OBSTACLE, CH_UNDETECTED, GRID, OBS_LEN};

fn load(name: &str, sampling: Sampling) -> Result<OnnxPolicy, ModelError> {
    OnnxPolicy::load(
        common::models_dir().join(name),
        &OnnxOptions {
            sampling,
            ..OnnxOptions::default()
        },
    )
}

fn must_load(name: &str, sampling: Sampling) -> OnnxPolicy {
    match load(name, sampling) {
        Ok(p) => p,
        Err(e) => panic!("loading {name} failed: {e}"),
    }
}

fn grid(seed: u32) -> Box<[f32; OBS_LEN]> {
    let mut obs = Box::new([0.0f32; OBS_LEN]);
    let cells = GRID * GRID;
    for k in 0..6u32 {
        let i = ((seed.wrapping_mul(2654435761).wrapping_add(k * 97)) as usize) % cells;
        obs[CH_UNDETECTED * cells + i] = 1.0;
    }
    for col in 0..GRID {
        obs[CH_OBSTACLE * cells + (seed as usize % 10) * GRID + col] = 1.0;
    }
    obs
}

#[test]
fn test_model_loads_with_mask() {
    let p = must_load("test-policy.onnx", Sampling::Deterministic);
    assert!(p.has_mask());
}

#[test]
fn deterministic_outputs_repeat_and_stay_in_range() {
    let mut p = must_load("test-policy.onnx", Sampling::Deterministic);
    let obs = grid(3);
    let first = p.infer(&obs, ActionMask::default()).unwrap();
    for _ in 0..20 {
        assert_eq!(p.infer(&obs, ActionMask::default()).unwrap(), first);
    }
    for v in first.command() {
        assert!((-1.0..=1.0).contains(&v));
    }
    // the output depends on the input
    let empty = Box::new([0.0f32; OBS_LEN]);
    let other = p.infer(&empty, ActionMask::default()).unwrap();
    assert_ne!(first, other);
    // the test model observes when undetected landmarks are on the grid, not when the grid is empty
    assert!(first.observe, "{first:?}");
    assert!(!other.observe, "{other:?}");
}

#[test]
fn stochastic_outputs_vary() {
    let mut p = must_load("test-policy.onnx", Sampling::Stochastic);
    let obs = grid(5);
    let mut seen = Vec::new();
    for _ in 0..50 {
        let a = p.infer(&obs, ActionMask::default()).unwrap();
        for v in [a.forward, a.right, a.rotate] {
            assert!((-1.0..=1.0).contains(&v), "{a:?}");
        }
        seen.push(a);
    }
    // samples are clipped to [-1, 1], so single components repeat at the bounds; whole triples must not
    let distinct: std::collections::HashSet<[u32; 3]> = seen
        .iter()
        .map(|a| [a.forward.to_bits(), a.right.to_bits(), a.rotate.to_bits()])
        .collect();
    assert!(
        distinct.len() > 40,
        "sampled actions barely vary: {} distinct of 50",
        distinct.len()
    );
}

#[test]
fn masked_observe_is_never_chosen() {
    for sampling in [Sampling::Deterministic, Sampling::Stochastic] {
        let mut p = must_load("test-policy.onnx", sampling);
        let obs = grid(1);
        assert!(p.infer(&obs, ActionMask::default()).is_ok());
        for _ in 0..30 {
            assert!(
                !p.infer(
                    &obs,
                    ActionMask {
                        observe_allowed: false
                    }
                )
                .unwrap()
                .observe
            );
        }
    }
}

#[test]
fn wrong_shape_is_refused_with_a_clear_message() {
    let err = load("test-wrong-shape.onnx", Sampling::Deterministic)
        .err()
        .expect("the wrong-shaped model must be refused");
    let msg = err.to_string();
    assert!(matches!(err, ModelError::Shape { .. }), "{err:?}");
    assert!(msg.contains("obs_0"), "{msg}");
    assert!(
        msg.contains("[batch, 4, 20, 20]"),
        "found shape missing: {msg}"
    );
    assert!(
        msg.contains("[batch, 4, 30, 30]"),
        "expected shape missing: {msg}"
    );
}

#[test]
fn missing_file_is_a_typed_error() {
    let err = load("no-such-model.onnx", Sampling::Deterministic)
        .err()
        .unwrap();
    assert!(matches!(err, ModelError::MissingFile { .. }));
    assert!(err.to_string().contains("no-such-model.onnx"));
}

#[test]
fn a_non_model_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("junk.onnx");
    std::fs::write(&p, b"not an onnx model").unwrap();
    let err = OnnxPolicy::load(&p, &OnnxOptions::default()).err().unwrap();
    assert!(matches!(err, ModelError::Load { .. }), "{err:?}");
}

#[test]
fn a_model_without_mask_and_with_float_discrete_outputs_loads_and_runs() {
    let mut p = must_load("test-nomask-float.onnx", Sampling::Deterministic);
    assert!(!p.has_mask());
    let obs = grid(2);
    let a = p.infer(&obs, ActionMask::default()).unwrap();
    assert_eq!(p.infer(&obs, ActionMask::default()).unwrap(), a);
    // the agent overrules an observe the model cannot be told is masked
    assert!(
        !p.infer(
            &obs,
            ActionMask {
                observe_allowed: false
            }
        )
        .unwrap()
        .observe
    );
    let mut s = must_load("test-nomask-float.onnx", Sampling::Stochastic);
    assert!(s.infer(&obs, ActionMask::default()).is_ok());
}

#[test]
fn a_model_declaring_a_symbolic_size_that_is_really_wrong_is_refused() {
    // The file declares continuous outputs [batch, n_cont] and produces 2
    // actions. ONNX Runtime's shape inference may already resolve n_cont to 2
    // (then the declared check refuses it), else the probe run at load does.
    let err = load("test-symbolic-wrong.onnx", Sampling::Deterministic)
        .err()
        .expect("a model producing 2 continuous actions must be refused");
    let msg = err.to_string();
    assert!(matches!(err, ModelError::Shape { .. }), "{err:?}");
    assert!(
        msg.contains("deterministic_continuous_actions")
            && msg.contains(", 2]")
            && msg.contains("[batch, 3]"),
        "{msg}"
    );
}

#[test]
fn the_pruned_model_acts_like_the_whole_one() {
    // the shipped policy and the committed test models, both samplings
    let shipped = common::models_dir().join("policy.onnx");
    let files = [
        shipped,
        common::models_dir().join("test-policy.onnx"),
        common::models_dir().join("test-nomask-float.onnx"),
    ];
    for file in &files {
        let opts = |prune_graph| OnnxOptions {
            prune_graph,
            ..OnnxOptions::default()
        };
        let mut whole = OnnxPolicy::load(file, &opts(false)).unwrap();
        let mut pruned = OnnxPolicy::load(file, &opts(true)).unwrap();
        assert!(!whole.is_pruned());
        assert!(
            pruned.is_pruned(),
            "{} was not pruned (see the agent's warning)",
            file.display()
        );
        for seed in 0..50 {
            for mask in [
                ActionMask::default(),
                ActionMask {
                    observe_allowed: false,
                },
            ] {
                let (a, b) = (
                    whole.infer(&grid(seed), mask).unwrap(),
                    pruned.infer(&grid(seed), mask).unwrap(),
                );
                assert_eq!(a.observe, b.observe, "{} seed {seed}", file.display());
                for (x, y) in [
                    (a.forward, b.forward),
                    (a.right, b.right),
                    (a.rotate, b.rotate),
                ] {
                    assert!(
                        (x - y).abs() <= 1e-5,
                        "{} seed {seed}: {a:?} vs {b:?}",
                        file.display()
                    );
                }
            }
        }
        let mut sampled = OnnxPolicy::load(
            file,
            &OnnxOptions {
                sampling: Sampling::Stochastic,
                ..opts(true)
            },
        )
        .unwrap();
        assert!(sampled.is_pruned());
        let a = sampled.infer(&grid(3), ActionMask::default()).unwrap();
        assert!([a.forward, a.right, a.rotate].iter().all(|v| v.is_finite()));
    }
}

#[test]
fn a_repeated_grid_gets_the_same_decision_without_a_model_run() {
    let mut p = must_load("policy.onnx", Sampling::Deterministic);
    let scan = Scan {
        landmarks: vec![],
        agents: vec![],
        agent_headings: vec![],
        obstacles: vec![],
    };
    let repeats = |p: &OnnxPolicy| p.stats()["repeated_grids"].as_u64().unwrap();
    let decide = |p: &mut OnnxPolicy, seed: u32, mask: ActionMask| {
        let obs = grid(seed);
        p.decide(
            &Sensed {
                obs: &obs,
                scan: &scan,
                undetected_in_sight: 0,
                elapsed: 1,
            },
            mask,
        )
        .unwrap()
    };
    let first = decide(&mut p, 1, ActionMask::default());
    assert_eq!(decide(&mut p, 1, ActionMask::default()), first);
    assert_eq!(repeats(&p), 1);
    // another mask, another grid, then the first grid again: three model runs
    let masked = decide(
        &mut p,
        1,
        ActionMask {
            observe_allowed: false,
        },
    );
    assert!(!masked.observe);
    decide(&mut p, 2, ActionMask::default());
    assert_eq!(decide(&mut p, 1, ActionMask::default()), first);
    assert_eq!(repeats(&p), 1);
    assert_eq!(
        p.infer(&grid(1), ActionMask::default()).unwrap(),
        first,
        "the reused answer is the model's"
    );

    // sampled outputs are never reused
    let mut s = must_load("policy.onnx", Sampling::Stochastic);
    for _ in 0..3 {
        decide(&mut s, 1, ActionMask::default());
    }
    assert_eq!(repeats(&s), 0);
}
