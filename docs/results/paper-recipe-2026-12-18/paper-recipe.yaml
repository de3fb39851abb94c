model: paper-recipe.onnx
format: ML-Agents 2.0 ONNX layout (docs/design.md#6-policy-file-format), opset 9
algorithm: MA-POCA (lcx_train, PyTorch)
date: 2026-12-18T09:17Z
seed: 0
steps: 15004004
updates: 1466
episodes: 1959
wall_s: 5525.6
steps_per_s: 2715.4
config:
  seed: 0
  max_steps: 15000000
  checkpoint_minutes: 5.0
  log_every_updates: 1
  torch_threads: 2
  env:
    worlds: 40
    agents: 4
    max_steps: 20000
    threads: 0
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
    drive: unity
    encoder: gridsensor
  curriculum:
    stage_steps: 5000000
    n_o: 25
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
    learning_rate: 0.0003
    learning_rate_schedule: linear
    beta: 0.005
    epsilon: 0.2
    lambd: 0.95
    gamma: 0.99
    num_epoch: 3
    reward_strength: 1.0
    max_grad_norm: null
  bc:
    enabled: false
    teacher: greedy_plus
    teacher_speed: 1.0
    samples: 200000
    worlds: 8
    episode_decisions: 1000
    obstacles:
    - 0
    - 15
    action_noise: 0.3
    observe_flip: 0.05
    dagger_fraction: 0.0
    epochs: 4
    batch_size: 256
    learning_rate: 0.001
    observe_weight: auto
    log_sigma: -0.5
    critic_warmup_updates: 5
    keep_weight: 0.0
    keep_steps: 500000
    log_every: 200
evaluation: not evaluated
final_curriculum:
  stage: 3
  obstacles: 15
  destroy: 0.5
