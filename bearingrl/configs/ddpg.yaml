# DDPG on the radiolocation belief MDP: continuous velocity commands in [-1, 1]^2 (docs/model.md, sections 5-6).
# Shipped settings (docs/experiments/2026-12-15-results-learners-that-beat-random.md, "Learners that beat random"): those of the shipped td3 config, no
# belief grid, reward centred and scaled, gamma 0.95. Its cost and scores: docs/performance.md
# and docs/results.md.
# Every section maps to a dataclass (bearingrl/training/config.py); an unknown key fails with
# the list of valid keys. Override anything on the command line:
#   bearingrl train ddpg collector.total_frames=50000 env.n_particles=1000   (this file is the default)
algorithm: ddpg
seed: 0
threads: 1                  # torch threads; one is often fastest on small shared CPUs
device: cpu
run_dir: runs               # the run goes to runs/<name>/ (config.yaml, csv/, wandb/, checkpoints/)
name: null                  # null = ddpg_radio_s<seed>_<timestamp>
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
  action_space: continuous
  backend: fused            # numba simulator kernel (compiles once, cached; speed: docs/performance.md)
task:
  name: radiolocation
  num_envs: 16              # B environments stepped together
  reward: none              # none | weighted | entropy_collision | belief_only | potential
  reward_params: {}         # e.g. {lam: 2.0} for entropy_collision
  reward_loc: 2.5           # the agent learns from (r - reward_loc) * reward_scale; eq. 10 pays ~2.5/step
  reward_scale: 5.0         #   whatever the action, so this keeps Q-values O(1); "reward_raw" stays eq. 10
  features:
    mean_cov: true          # "belief_features": belief mean, spread, offset in the seeker's frame
    egocentric: false       # read the heading-rotated histogram "belief_ego" instead of "belief"
    frame_stack: 1          # stack the last K observations
model:
  grid_encoder: none        # cnn | mlp (on the flattened grid) | none (vector keys only; needs mean_cov)
  cnn_channels: [16, 32]
  grid_hidden: [256]
  embedding_dim: 128
  hidden: [128, 128]
  activation: relu
  extra_keys: []
collector:
  total_frames: 102400
  frames_per_batch: 1024    # 64 steps of 16 envs
  init_random_frames: 5120
  learning_starts: null     # null = init_random_frames
buffer:
  size: 100000
  batch_size: 256
  prioritized: false        # needs torchrl's compiled extension
  alpha: 0.6
  beta: 0.4
  in_checkpoint: true       # exact resume (the buffer's size on disk: docs/training.md)
update:
  utd_ratio: 0.5            # gradient updates per collected frame
algo:
  gamma: 0.95               # as for DQN, where 0.99 learned slower in one run
  loss_function: l2
  target_update: soft
  tau: 0.01
  actor_lr: 1.0e-4
  critic_lr: 5.0e-4
  noise: gaussian           # gaussian | ou
  noise_std: 0.2            # x the action half-range (1 here)
  noise_scale_init: 1.0     # the noise std is scaled linearly from init to end
  noise_scale_end: 0.25
  noise_annealing_frames: 40000
  ou_theta: 0.15
  grad_clip_norm: null
  weight_decay: 0.0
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
