algorithm: csac
seed: 0
threads: 1
device: cpu
run_dir: runs
name: null
env:
  domain_size_m: 200.0
  dt_s: 1.0
  horizon: 100
  seeker_speed_mps: 5.0
  max_turn_deg: null
  target_speed_mps: 1.7
  seeker_start: null
  target_start: null
  sensor: bearing
  sigma_deg: 5.0
  filter_sigma_deg: null
  p_correct: 0.9
  filter_p_correct: null
  n_particles: 2000
  target_speed_max_mps: null
  pos_noise_m: 1.0
  vel_noise_mps: 0.05
  ess_fraction: null
  inject_fraction: 0.0
  bins: 50
  obs_bins: 25
  safe_distance_m: 15.0
  lambda_entropy: 1.0
  lambda_tracking: 1.0
  lambda_collision: 1.0
  action_space: continuous
  n_headings: 24
  backend: fused
  randomize: null
task:
  name: radiolocation
  num_envs: 16
  reward: weighted
  reward_params:
    l1: 5.0
    l2: 1.0
    l3: 1.0
  reward_loc: 4.71
  reward_scale: 2.0
  features:
    mean_cov: true
    egocentric: false
    frame_stack: 1
    filter_params: false
    particle_set: 0
    sensor_type: false
    greedy_scores: true
  shield:
    enabled: true
    mode: project
    threshold: 0.02
    distance_m: 18.0
  constraint:
    enabled: false
    target_rate: 0.01
    lr: 50.0
    multiplier_init: 0.0
    multiplier_max: 100.0
model:
  grid_encoder: none
  grid_hidden:
  - 256
  cnn_channels:
  - 16
  - 32
  set_hidden:
  - 32
  - 32
  embedding_dim: 128
  hidden:
  - 128
  - 128
  activation: relu
  extra_keys:
  - action_mask
collector:
  total_frames: 153600
  frames_per_batch: 1024
  init_random_frames: 5120
  learning_starts: null
buffer:
  size: 100000
  batch_size: 512
  prioritized: false
  alpha: 0.6
  beta: 0.4
  in_checkpoint: true
update:
  utd_ratio: 0.25
eval:
  interval_frames: 10240
  episodes: 16
  seed_offset: 1000
  max_steps: 1000
  burn_in_steps: 20
logger:
  csv: true
  wandb_mode: offline
  project: bearingrl
  group: null
  progress_bar: true
checkpoint:
  interval_frames: 20480
  keep: 5
algo:
  gamma: 0.95
  loss_function: l2
  target_update: soft
  tau: 0.04
  hard_update_interval: 50
  grad_clip_norm: 10.0
  weight_decay: 0.0
  optimizer_impl: fused
  actor_lr: 0.0003
  critic_lr: 0.0005
  alpha_lr: 0.0003
  alpha_init: 0.1
  fixed_alpha: false
  target_entropy_per_dim: -1.0
  num_qvalue_nets: 2
  scale_lb: 0.001
  safety_weight: 0.0
  greedy_prior_speed: 0.95
