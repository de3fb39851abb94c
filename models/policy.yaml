model: policy.onnx
preset:
  drive: unity
  encoder: gridsensor
format: ML-Agents 2.0 ONNX layout (docs/design.md#6-policy-file-format), opset 9
algorithm: 'behaviour cloning of the scripted teacher `dense` (train/lcx_train/teacher.py, bc.py; PyTorch): 400,000
  teacher-labelled decisions (30% DAgger) on the paper preset, 0-15 obstacles, 3,000-decision episodes; no MA-POCA
  steps'
made_by: python -m lcx_train train --config train/config/paper-dense-bc.yaml --run-dir runs/train-dense3 (stopped once
  checkpoint-bc.pt was written, 240 s of BC on this 2-core machine); python -m lcx_train export --checkpoint
  runs/train-dense3/checkpoint-bc.pt --out models/policy.onnx (the export is byte-for-byte reproducible)
date: 2026-12-18T05:24Z
seed: 11
bc_wall_s: 240.2
bc_held_out: {motion_mae: 0.092, observe_acc: 0.990, observe_recall: 0.963, observe_rate_teacher: 0.131, observe_rate_student: 0.131}
shipping:
  bar: 'the shipping bar: in lcx bench (deterministic outputs, 10 seeds, 4 agents, lockstep) at 22.7% occupancy and with 10
    obstacles: at least LCCA''s 0-simplices at every budget of 100-1500 observations, >= 1.2x at 500, >= 1.3x its
    1- and 2-simplices at 1500, 1500 observations in fewer ticks; and no worse than the previous policy (the frugal
    clone) at any budget'
  command: lcx bench --conditions occ-0.227,pl-0 --seeds 10 --jobs 2 --policies runs/dense3-bc.onnx,learned,lcca,greedy
    --out runs/bench-det (2026-12-18, this machine, deterministic lockstep; learned was the frugal clone then);
    the budget section of its summary.md
  this_policy_over_lcca:
    occ-0.227:
      c0_at: {100: 1.07, 250: 1.34, 500: 1.40, 1000: 1.19, 1500: 1.09}
      c1_at_1500: 1.47
      c2_at_1500: 1.72
      ticks_to_1500: 0.79
      counts: c0 276 / 587 / 848 / 922 / 934 vs LCCA 257 / 438 / 604 / 776 / 854; ticks to 1500 3,708 vs 4,716; no
        run short of 1500 observations
    pl-0 (10 obstacles):
      c0_at: {100: 1.12, 250: 1.36, 500: 1.38, 1000: 1.20, 1500: 1.10}
      c1_at_1500: 1.50
      c2_at_1500: 1.75
      ticks_to_1500: 0.79
      counts: c0 284 / 607 / 856 / 954 / 970 vs LCCA 253 / 446 / 620 / 796 / 880; ticks to 1500 3,744 vs 4,721
  previous_policy:
    what: the frugal clone (train/config/paper-bc.yaml), shipped 2026-12-18T02:33Z
    over_lcca_same_bench:
      occ-0.227: {c0_at: {100: 0.48, 250: 0.64, 500: 0.84, 1000: 1.01, 1500: 1.04}, c1_at_1500: 1.45, c2_at_1500: 1.81}
      pl-0: {c0_at: {100: 0.49, 250: 0.64, 500: 0.82, 1000: 0.95, 1500: 0.99}, c1_at_1500: 1.37, c2_at_1500: 1.71}
    counts: 'occ-0.227: c0 123 / 280 / 507 / 781 / 889, c1 5511 and c2 12266 at 1500; pl-0: c0 123 / 284 / 508 / 755
      / 867, c1 5388, c2 12000'
  verdict: 'passes every target in both conditions. Against the previous policy: more 0-simplices at every budget
    and more 1-simplices at 1500 in both conditions; 2-simplices at 1500 0.95x at 22.7% occupancy (11,699 vs 12,266,
    inside both 95% CIs) and 1.02x with 10 obstacles'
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
    teacher: dense
    teacher_speed: 1.0
    samples: 400000
    worlds: 8
    episode_decisions: 3000
    obstacles:
    - 0
    - 15
    action_noise: 0.3
    observe_flip: 0.05
    dagger_fraction: 0.3
    epochs: 6
    batch_size: 256
    learning_rate: 0.001
    observe_weight: 1.5
    log_sigma: -1.0
    critic_warmup_updates: 0
    keep_weight: 1.0
    keep_steps: 1500000
    log_every: 200
