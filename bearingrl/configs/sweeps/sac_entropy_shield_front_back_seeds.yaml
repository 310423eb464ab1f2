# The 3 seeds of the front/back discrete SAC (bearingrl/configs/sac_entropy_shield_front_back.yaml), each
# trial scored by the mean of its last 5 checkpoints' weights, with its shield, on 250 episodes of
# the front_back validation set (the choice among the seeds is made there; docs/results.md,
# "Discrete SAC").
#   bearingrl sweep --config sac_entropy_shield_front_back_seeds && bearingrl sweep-report sac_entropy_shield_front_back_seeds
name: sac_entropy_shield_front_back_seeds
algorithm: sac
config: sac_entropy_shield_front_back
overrides: []
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v2val_front_back
  episodes: 250
  average: 5
max_failures: 2
cpus_per_trial: 1
asha: null
