# dqn_entropy_shield with the strict shield (threshold 0.01, d = 20 m: a 5 m margin), seeds 0-2
# (docs/experiments/2026-12-15-results-where-the-learners-stand-three-seeds-each-against.md, "Where the learners stand"): fewer near collisions, more tracking error.
#   bearingrl sweep --config dqn_entropy_shield_strict && bearingrl sweep-report dqn_entropy_shield_strict
name: dqn_entropy_shield_strict
algorithm: dqn
config: dqn_entropy_shield
overrides:
  - task.shield.threshold=0.01
  - task.shield.distance_m=20.0
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v1
max_failures: 2
cpus_per_trial: 1
asha: null
