# The paper's setup (docs/design.md#8-curriculum) with ML-Agents' MA-POCA defaults.
# buffer = time_horizon x worlds x agents = 64 x 40 x 4 = 10240 agent samples.
seed: 0
max_steps: 15000000          # 3 stages x 5 M agent steps
checkpoint_minutes: 5
env:
  worlds: 40
  agents: 4
  max_steps: 20000           # physics steps per episode (4000 decisions)
  threads: 0                 # sim on all cores (rayon)
curriculum:
  stage_steps: 5000000
  n_o: 25
  n_l: 5
  max_obstacles: 15
  p_start: 0.05
  p_step: 0.05
  p_max: 0.5
torch_threads: 2            # both cores for the update (docs/training.md section 12)
network:
  hidden_units: 256
  num_layers: 2
poca:
  batch_size: 1024
  time_horizon: 64
  learning_rate: 3.0e-4
  learning_rate_schedule: linear
  beta: 5.0e-3
  epsilon: 0.2
  lambd: 0.95
  gamma: 0.99
  num_epoch: 3
  reward_strength: 1.0
