# The 3 seeds of the default-world discrete SAC (bearingrl/configs/sac_entropy_shield.yaml), each
# trial scored by the mean of its last 5 checkpoints' weights, with its shield, on the default
# world's validation set (the choice among the seeds is made on all four validation sets with
# bearingrl compare --eval-set suite-v2-val; docs/experiments/2026-12-22-results-discrete-sac-in-the-bearing-worlds-chosen-on.md, "Discrete SAC in the bearing worlds").
#   bearingrl sweep --config sac_entropy_shield_seeds && bearingrl sweep-report sac_entropy_shield_seeds
# One seed alone: bearingrl train sac --config sac_entropy_shield seed=1
name: sac_entropy_shield_seeds
algorithm: sac
config: sac_entropy_shield
overrides: []
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v2val_default
  average: 5
max_failures: 2
cpus_per_trial: 1
asha: null
