# The previous shipped DQN settings (UTD 1, batch 256, tau 0.01), 3 seeds: the side-by-side
# baseline of the time-to-quality table (docs/experiments/2026-12-15-performance-training-throughput-and-time-to-quality.md, "Training throughput").
# (In that table seeds 1-2 ran as this sweep; seed 0 was the timed run.)
#   bearingrl sweep --config dqn_seeds_utd1 && bearingrl sweep-report dqn_seeds_utd1
name: dqn_seeds_utd1
algorithm: dqn
config: dqn
overrides:
  - update.utd_ratio=1.0
  - buffer.batch_size=256
  - algo.tau=0.01
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v1
max_failures: 2
cpus_per_trial: 1
asha: null
