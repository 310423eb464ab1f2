# DDPG on gymnasium Pendulum-v1: the same code as on the radiolocation env (a sanity check).
# Target: mean deterministic evaluation return above -250 within 10k frames.
algorithm: ddpg
seed: 0
threads: 1
run_dir: runs/sanity
task:
  name: Pendulum-v1
  num_envs: 1
model:
  hidden: [256, 256]
  activation: relu
collector:
  total_frames: 10000
  frames_per_batch: 200
  init_random_frames: 1000
buffer:
  size: 100000
  batch_size: 256
update:
  utd_ratio: 1.0
algo:
  gamma: 0.99
  loss_function: l2
  target_update: soft
  tau: 0.005
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  noise: gaussian
  noise_std: 0.1        # x the action half-range 2 = 0.2 absolute
eval:
  interval_frames: 1000
  episodes: 5
  max_steps: 200
checkpoint:
  interval_frames: 0
logger:
  wandb_mode: disabled
