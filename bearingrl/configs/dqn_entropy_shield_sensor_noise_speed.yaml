# The sensor-and-noise DQN (dqn_entropy_shield_sensor_noise.yaml) with the target speed in the
# mix too: every episode of every env draws its target speed from 1.2-2.8 m/s (the suite's 1.7
# and 2.5 inside; the filter's prior speed range follows it), its bearing noise from 4-11 deg
# and, with probability 0.3, the front/back sensor (p = 0.9). The policy reads only which sensor
# it has (task.features.sensor_type). Its 3 seeds:
#   bearingrl sweep --config dqn_entropy_shield_sensor_noise_speed_seeds
algorithm: dqn
seed: 0
threads: 1                  # torch threads; one is often fastest on small shared CPUs
device: cpu
run_dir: runs               # the run goes to runs/<name>/ (config.yaml, csv/, wandb/, checkpoints/)
name: null                  # null = dqn_radio_s<seed>_<timestamp>
env:                        # bearingrl.config.EnvConfig (the world, sensor, filter, reward)
  domain_size_m: 200.0
  horizon: 100
  seeker_speed_mps: 5.0
  target_speed_mps: 1.7
  sigma_deg: 5.0
  n_particles: 2000
  bins: 50
  obs_bins: 25
  safe_distance_m: 15.0
  lambda_entropy: 1.0
  lambda_tracking: 1.0
  lambda_collision: 1.0
  action_space: discrete
  n_headings: 24
  backend: eager            # randomize needs it: the fused kernel runs one world per batch
  randomize:                # drawn per env at every episode start (docs/model.md, section 8)
    front_back_prob: [0.3, 0.3]  # a share 0.3 of the episodes with the front/back sensor
    sigma_deg: [4.0, 11.0]       # the true bearing noise (deg), drawn per episode
    target_speed_mps: [1.2, 2.8] # the true target speed (m/s), drawn per episode
task:
  name: radiolocation
  num_envs: 16              # B environments stepped together
  reward: weighted          # l1 H_n + l2 E_n + l3 C; "reward_raw" and every table stay eq. 10 (1, 1, 1)
  reward_params: {l1: 5.0, l2: 1.0, l3: 1.0}
  reward_loc: 4.71          # about the per-step mean under the random policy (5 x 0.556 + 0.950 + 0.977)
  reward_scale: 2.0
  features:
    mean_cov: true          # "belief_features": belief mean, spread, offset in the seeker's frame
    egocentric: false       # read the heading-rotated histogram "belief_ego" instead of "belief"
    frame_stack: 1          # stack the last K observations
    sensor_type: true       # "sensor_type": 1.0 where the episode's sensor is the front/back one
  shield:
    enabled: true
    mode: mask              # the greedy action, the exploration and the warm-up keep to the safe actions
    threshold: 0.02         # largest predicted belief mass within safe_distance_m of the next position
    safe_distance_m: 18.0
model:
  grid_encoder: none        # cnn | mlp (on the flattened grid) | none (vector keys only; needs mean_cov)
  cnn_channels: [16, 32]
  grid_hidden: [256]
  embedding_dim: 128
  hidden: [128, 128]
  activation: relu
  extra_keys: []
collector:
  total_frames: 153600      # about 4.5 min of one core
  frames_per_batch: 1024    # 64 steps of 16 envs
  init_random_frames: 5120
  learning_starts: null     # null = init_random_frames
buffer:
  size: 100000
  batch_size: 512           # with utd_ratio 0.25: each frame is sampled about as often as at 256 x 0.5
  prioritized: false        # needs torchrl's compiled extension
  alpha: 0.6
  beta: 0.4
  in_checkpoint: true       # exact resume; about 5 kB per transition with the grid at obs_bins 25, < 1 kB without
update:
  utd_ratio: 0.25           # gradient updates per collected frame (1.0 before: 3.3x the CPU, same tracking error)
algo:
  gamma: 0.95               # 0.99 learned slower in one run (10.1 m against 8.0 m at 61k frames)
  loss_function: l2
  lr: 5.0e-4
  double_dqn: true
  target_update: soft       # hard | soft
  hard_update_interval: 500 # gradient updates between target copies
  tau: 0.04                 # soft updates only; 4x the old 0.01 for 4x fewer updates
  eps_init: 1.0
  eps_end: 0.05
  eps_annealing_frames: 50000
  grad_clip_norm: 10.0
  weight_decay: 0.0
  update_impl: direct       # direct (the DQNLoss maths on plain tensors, ~1.4x cheaper per update) | torchrl (DQNLoss)
eval:
  interval_frames: 10240
  episodes: 16              # one batched env of 16, reseeded identically every time
  seed_offset: 1000
  burn_in_steps: 20
logger:
  csv: true
  wandb_mode: offline       # offline | online | disabled (--wandb overrides)
  project: bearingrl
  group: null
  progress_bar: true
checkpoint:
  interval_frames: 20480
  keep: 5
