# The run that fits one 2-core machine in about an hour (docs/training.md
# section 6; its policy was not shipped). Paper hyper-parameters (paper.yaml) except:
# - 16 worlds (buffer 64 x 16 x 4 = 4096 agent samples per update, batch 1024),
# - stages of 600 k agent steps instead of 5 M,
# - episodes of 5000 physics steps (1000 decisions) instead of 20000, so the
#   curriculum sees enough episodes to add obstacles,
# - reward strength 0.01 (returns of order 1 instead of 100 - 5000, which the
#   clipped value loss with epsilon 0.2 can follow).
seed: 7
max_steps: 3000000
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
  stage_steps: 600000
  n_o: 25
  n_l: 5
  max_obstacles: 15
network:
  hidden_units: 256
  num_layers: 2
poca:
  batch_size: 1024
  time_horizon: 64
  learning_rate: 3.0e-4
  beta: 5.0e-3
  epsilon: 0.2
  lambd: 0.95
  gamma: 0.99
  num_epoch: 3
  reward_strength: 0.01
