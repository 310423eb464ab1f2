# The 3-seed sweep behind the shipped TD3 row of docs/results.md: configs/td3.yaml, seeds 0-2,
# each trial's final policy scored on the 100 episodes of evaluation set v1.
#   bearingrl sweep --config td3_seeds && bearingrl sweep-report td3_seeds
name: td3_seeds
algorithm: td3
config: td3
overrides: []
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v1
max_failures: 2
cpus_per_trial: 1
asha: null
