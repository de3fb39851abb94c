# The paper's world: the authors' Unity drive and ML-Agents'
# GridSensor layout, otherwise cpu-bc.yaml (behaviour cloning from a
# scripted teacher, then MA-POCA with a fading BC term). Differences:
# - env.drive: unity, env.encoder: gridsensor;
# - bc.teacher: frugal (greedy_plus's motion, an observe rule that spends
#   the observation budget on views with something new; teacher.py);
# - max_steps 1.5 M and keep_steps 1.5 M: on this world the teacher reaches
#   1500 observations in ~1000 decisions (44,000 on the bounded one), so episodes
#   are short and a run fits 50 minutes of this machine.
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
  teacher: frugal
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
  keep_steps: 1500000
