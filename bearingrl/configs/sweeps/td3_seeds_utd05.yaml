# The previous shipped TD3 settings (UTD 0.5, tau 0.01, actor / critic lr 1e-4 / 5e-4), 3 seeds:
# the side-by-side baseline of the time-to-quality table (docs/performance.md, "Training
# throughput"), and the TD3 rows of docs/results.md before the faster settings were shipped.
#   bearingrl sweep --config td3_seeds_utd05 && bearingrl sweep-report td3_seeds_utd05
name: td3_seeds_utd05
algorithm: td3
config: td3
overrides:
  - update.utd_ratio=0.5
  - algo.tau=0.01
  - algo.actor_lr=1.0e-4
  - algo.critic_lr=5.0e-4
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v1
max_failures: 2
cpus_per_trial: 1
asha: null
