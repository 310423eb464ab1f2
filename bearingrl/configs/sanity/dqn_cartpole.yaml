# DQN on gymnasium CartPole-v1: the same code as on the radiolocation env (a sanity check).
# Target: mean deterministic evaluation return >= 475 within 300k frames.
# Hyper-parameters follow torchrl's sota-implementations/dqn cartpole config.
algorithm: dqn
seed: 0
threads: 1
run_dir: runs/sanity
task:
  name: CartPole-v1
  num_envs: 1
model:
  hidden: [120, 84]
  activation: relu
collector:
  total_frames: 300000
  frames_per_batch: 1000
  init_random_frames: 10000
buffer:
  size: 10000
  batch_size: 128
update:
  utd_ratio: 0.1        # 100 updates per 1000-frame batch
algo:
  gamma: 0.99
  loss_function: l2
  lr: 2.5e-4
  double_dqn: false
  target_update: hard
  hard_update_interval: 50
  eps_init: 1.0
  eps_end: 0.05
  eps_annealing_frames: 250000
eval:
  interval_frames: 10000
  episodes: 5
  max_steps: 500
checkpoint:
  interval_frames: 0
logger:
  wandb_mode: disabled
