# The learner that beats greedy on v1 (docs/experiments/2026-12-15-results-where-the-learners-stand-three-seeds-each-against.md, "Where the learners stand"): the
# shielded, entropy-weighted DQN (bearingrl/configs/dqn_entropy_shield.yaml), seeds 0-2, each
# trial scored by the mean of the weights of its last 5 checkpoints (81,920 to 153,600 frames;
# evaluation.average, as `bearingrl export --average 5` writes it), with its shield, on the 100
# episodes of evaluation set v1. The same trials as dqn_entropy_shield_seeds; only the scored
# policy differs.
#   bearingrl sweep --config dqn_entropy_shield_avg5_seeds && bearingrl sweep-report dqn_entropy_shield_avg5_seeds
name: dqn_entropy_shield_avg5_seeds
algorithm: dqn
config: dqn_entropy_shield
overrides: []
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v1
  average: 5
max_failures: 2
cpus_per_trial: 1
asha: null
