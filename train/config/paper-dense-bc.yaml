# paper-bc.yaml with the teacher `dense` (teacher.py): it waits for
# views with many new landmarks (>= 40 undetected cells in sight within 15 m)
# or observes the landmark it drove to once within 3 m, and pads the count
# with frugal's ring only where nothing undetected is on the grid.
# bc.episode_decisions 3000: the teacher reaches 1000 observations after
# ~1,600 decisions, so 1000-decision episodes would never show the clone the
# known country where it pads. bc.samples 400 k, bc.epochs 6 and
# bc.observe_weight 1.5 (not auto): with auto (3.6 here) the clone observed
# 30% more often than the teacher and found 0.92x LCCA's landmarks at 100
# observations, against 1.12x with these (docs/training.md section 11).
# critic_warmup_updates 0: the shipped file is the BC clone. Otherwise as
# paper-bc.yaml.
seed: 11
max_steps: 1500000
checkpoint_minutes: 5
env:
  worlds: 16
  agents: 4
  max_steps: 5000
  threads: 1
  drive: unity
  encoder: gridsensor
curriculum:
  stage_steps: 200000
  n_o: 12
  n_l: 5
  max_obstacles: 15
network:
  hidden_units: 256
  num_layers: 2
poca:
  batch_size: 1024
  time_horizon: 64
  learning_rate: 1.0e-4
  beta: 1.0e-3
  epsilon: 0.15
  lambd: 0.95
  gamma: 0.99
  num_epoch: 3
  reward_strength: 0.01
bc:
  enabled: true
  teacher: dense
  samples: 400000
  worlds: 8
  episode_decisions: 3000
  obstacles: [0, 15]
  action_noise: 0.3
  observe_flip: 0.05
  dagger_fraction: 0.3
  epochs: 6
  batch_size: 256
  learning_rate: 1.0e-3
  observe_weight: 1.5
  log_sigma: -1.0
  critic_warmup_updates: 0
  keep_weight: 1.0
  keep_steps: 1500000
