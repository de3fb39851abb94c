# A tiny run for tests: 2 worlds x 4 agents, small network, short episodes.
seed: 1
max_steps: 512
checkpoint_minutes: 100
env:
  worlds: 2
  agents: 4
  max_steps: 100             # 20 decisions per episode
  threads: 1
curriculum:
  stage_steps: 128
  n_o: 1
  n_l: 1
  max_obstacles: 3
network:
  hidden_units: 32
  num_layers: 2
poca:
  batch_size: 64
  time_horizon: 16
  num_epoch: 2
  reward_strength: 0.01
