# cpu.yaml with a behaviour-cloning start (lcx_train/bc.py): the actor first
# imitates a scripted teacher on the grid (lcx_train/teacher.py,
# "greedy_plus": GreedyPolicy's target-and-observe rule plus a frontier drive),
# the critic is warmed up with the actor frozen, then MA-POCA fine-tunes on
# the reward of docs/design.md#7-reward with a BC term that fades out. Differences from cpu.yaml:
# - bc: section (200 k teacher-labelled decisions on 0-15 obstacles, 30% DAgger),
# - a gentler MA-POCA (lr 1e-4, beta 1e-3, epsilon 0.15) so that the
#   fine-tune starts from the cloned behaviour instead of unlearning it,
# - shorter stage 1 and faster obstacles (stage 200 k agent steps, n_o 12):
#   the cloned policy already explores, and the evaluation has 10 obstacles.
seed: 11
max_steps: 2500000
checkpoint_minutes: 5
env:
  worlds: 16
  agents: 4
  max_steps: 5000
  threads: 1
  # the bounded world, which this config's runs were made on (the default is the paper's)
  drive: bounded
  encoder: lcx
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
  teacher: greedy_plus
  samples: 200000
  worlds: 8
  episode_decisions: 1000
  obstacles: [0, 15]
  action_noise: 0.3
  observe_flip: 0.05
  dagger_fraction: 0.3
  epochs: 4
  batch_size: 256
  learning_rate: 1.0e-3
  observe_weight: auto
  log_sigma: -1.0
  critic_warmup_updates: 5
  keep_weight: 1.0
  keep_steps: 2500000
