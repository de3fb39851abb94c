model: policy-bounded.onnx
preset: {drive: bounded, encoder: lcx}
note: the bounded preset's policy, trained with MA-POCA; run it with lcx up --policy models/policy-bounded.onnx --drive bounded --encoder lcx (models/policy.onnx is the paper preset's)
format: ML-Agents 2.0 ONNX layout (docs/design.md#6-policy-file-format), opset 9
algorithm: MA-POCA (lcx_train, PyTorch)
date: 2026-12-15T00:07Z
seed: 11
steps: 2328320
updates: 569
episodes: 576
wall_s: 4501.2
steps_per_s: 517.3
config:
  seed: 11
  max_steps: 2500000
  checkpoint_minutes: 5
  log_every_updates: 1
  torch_threads: 1
  env:
    worlds: 16
    agents: 4
    max_steps: 5000
    threads: 1
    reward:
      simplex_weights:
      - 1.0
      - 1.5
      - 2.0
      comm: -2.0
      collision: -5.0
      completion: 5000.0
      per_step: -0.2
      completion_fraction: 0.95
    arena: null
    footprints: null
  curriculum:
    stage_steps: 200000
    n_o: 12
    n_l: 5
    max_obstacles: 15
    p_start: 0.05
    p_step: 0.05
    p_max: 0.5
  obstacles: 0
  destroy: 0.0
  network:
    hidden_units: 256
    num_layers: 2
  poca:
    batch_size: 1024
    time_horizon: 64
    learning_rate: 0.0001
    learning_rate_schedule: linear
    beta: 0.001
    epsilon: 0.15
    lambd: 0.95
    gamma: 0.99
    num_epoch: 3
    reward_strength: 0.01
    max_grad_norm: null
  bc:
    enabled: true
    teacher: greedy_plus
    samples: 200000
    worlds: 8
    episode_decisions: 1000
    obstacles:
    - 0
    - 15
    action_noise: 0.3
    observe_flip: 0.05
    dagger_fraction: 0.3
    epochs: 4
    batch_size: 256
    learning_rate: 0.001
    observe_weight: auto
    log_sigma: -1.0
    critic_warmup_updates: 5
    keep_weight: 1.0
    keep_steps: 2500000
    log_every: 200
evaluation: 'lcx up via train/eval_lcx_up.py, lockstep, seeds 1-10, 10 obstacles,
  p_l 0, counts at 1500 observations, deterministic outputs: 914.5 +- 25.1 / 5526.1
  +- 148.5 / 12575.7 +- 337.5 (0/1/2-simplices) vs LCCA 879.3 +- 16.0 / 3912.7 +-
  122.0 / 6968.0 +- 290.2 measured in the same session = 1.04 / 1.41 / 1.80x LCCA;
  stochastic 0.98 / 1.36 / 1.79x. The acceptance figure (1.2x LCCA''s 0-simplices,
  docs/design.md#12-source-facts-and-paper-figures) is not met and cannot be on
  these maps: they hold 939-1016 landmarks (mean 978), 1.2 x 879.3 = 1055. Details:
  docs/training.md section 7.'
final_curriculum:
  stage: 3
  obstacles: 15
  destroy: 0.5
