# TD3 on the radiolocation belief MDP: continuous velocity commands in [-1, 1]^2 (docs/model.md, sections 5-6).
# Shipped settings: no belief grid (the network reads the pose and belief_features), reward
# centred and scaled, gamma 0.95, the direct update (algo.update_impl), UTD 0.15 with faster
# learning rates and targets than the previous settings (UTD 0.5: td3_seeds_utd05);
# docs/performance.md has the side-by-side table of their CPU time and docs/results.md the
# 3-seed rows (bearingrl sweep --config td3_seeds).
# Every section maps to a dataclass (bearingrl/training/config.py); an unknown key fails with
# the list of valid keys. Override anything on the command line:
#   bearingrl train td3 collector.total_frames=50000 env.n_particles=1000   (this file is the default)
algorithm: td3
seed: 0
threads: 1                  # torch threads; one is often fastest on small shared CPUs
device: cpu
run_dir: runs               # the run goes to runs/<name>/ (config.yaml, csv/, wandb/, checkpoints/)
name: null                  # null = td3_radio_s<seed>_<timestamp>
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
  total_frames: 153600      # its CPU time: docs/performance.md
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
  utd_ratio: 0.15           # gradient updates per collected frame (the side-by-side: docs/performance.md)
algo:
  gamma: 0.95               # as for DQN, where 0.99 learned slower in one run
  loss_function: l2
  target_update: soft
  tau: 0.03                 # with fewer updates the targets move faster (0.01 at UTD 0.5 before)
  actor_lr: 2.0e-4          # 1.0e-4 / 5.0e-4 at UTD 0.5 before; at UTD 0.25 those never learned (16.9 m)
  critic_lr: 1.0e-3
  noise: gaussian           # gaussian | ou
  noise_std: 0.2            # x the action half-range (1 here)
  noise_scale_init: 1.0     # the noise std is scaled linearly from init to end
  noise_scale_end: 0.25
  noise_annealing_frames: 40000
  ou_theta: 0.15
  grad_clip_norm: null
  weight_decay: 0.0
  policy_delay: 2            # actor and target updates every 2 critic updates
  policy_noise: 0.2         # target smoothing noise, x the action half-range
  noise_clip: 0.5
  num_qvalue_nets: 2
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
