model: policy.onnx
preset:
  drive: unity
  encoder: gridsensor
format: ML-Agents 2.0 ONNX layout (docs/design.md#6-policy-file-format), opset 9
algorithm: 'behaviour cloning of the scripted teacher `frugal` (train/lcx_train/teacher.py, bc.py; PyTorch): 200,000
  teacher-labelled decisions (30% DAgger) on the paper preset, 0-15 obstacles; no MA-POCA steps (the fine-tune of
  greedy_plus''s clone, 0.77 M steps, changed the budget curve by under 4% at every budget and was stopped)'
made_by: python -m lcx_train train --config train/config/paper-bc.yaml --run-dir runs/train-frugal (stopped once
  checkpoint-bc.pt was written, 298 s of BC on this 2-core machine); python -m lcx_train export --checkpoint runs/train-frugal/checkpoint-bc.pt
  --out models/policy.onnx --yaml models/policy.yaml
date: 2026-12-18T02:33Z
seed: 11
bc_wall_s: 298.4
shipping:
  bar: 'issue 12: at least as good against LCCA, at every budget of 100-1500 observations, as the previous shipped
    policy (models/policy-bounded.onnx) was against LCCA on its world'
  command: lcx bench --drive unity --encoder gridsensor --conditions occ-0.227,pl-0 --policies runs/frugal-bc.onnx,lcca
    --seeds 10 --jobs 2 --out runs/bench-paper-bc; python3 scripts/budget_table.py runs/bench-paper-bc (2026-12-18,
    this machine; deterministic outputs, 4 agents, lockstep)
  this_policy_over_lcca:
    occ-0.227:
      c0_at:
        100: 0.48
        250: 0.62
        500: 0.82
        1000: 1.02
        1500: 1.06
      c1_at_1500: 1.45
      c2_at_1500: 1.8
      ticks: 2.62
      counts: c0 122 / 278 / 504 / 780 / 898 vs LCCA 254 / 452 / 614 / 762 / 846; 1 of 10 runs short of 1500 observations
        at the 120,000-tick cap
    pl-0 (10 obstacles):
      c0_at:
        100: 0.5
        250: 0.65
        500: 0.81
        1000: 1.02
        1500: 1.05
      c1_at_1500: 1.45
      c2_at_1500: 1.79
      ticks: 0.32
      counts: c0 123 / 282 / 504 / 808 / 927 vs LCCA 247 / 435 / 623 / 794 / 881
  previous_policy_over_lcca_on_its_world:
    occ-0.227:
      c0_at:
        100: 0.42
        250: 0.58
        500: 0.74
        1000: 0.99
        1500: 1.02
    pl-0 (10 obstacles):
      c0_at:
        100: 0.43
        250: 0.57
        500: 0.75
        1000: 1.02
        1500: 1.04
    source: docs/results/sweep-2026-12-15-pinned (bounded preset), as issue 13 tabulates it
  verdict: 'passes at every budget in both conditions (at 1000 with 10 obstacles equal, 1.02). Below LCCA at 100-500
    observations: issue 13''s targets are not met'
config:
  seed: 11
  max_steps: 1500000
  checkpoint_minutes: 5.0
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
    drive: unity
    encoder: gridsensor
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
    teacher: frugal
    teacher_speed: 1.0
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
    keep_steps: 1500000
    log_every: 200
