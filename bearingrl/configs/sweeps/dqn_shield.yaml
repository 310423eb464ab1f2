# DQN trained and evaluated with the safety shield as an action mask (docs/training.md, "Training
# with the shield"): two shield settings, three seeds each, every trial's final policy scored with
# its own shield on the 100 episodes of evaluation set v1 (docs/experiments/2026-12-15-results-where-the-learners-stand-three-seeds-each-against.md).
#   bearingrl sweep --config dqn_shield && bearingrl sweep-report dqn_shield
name: dqn_shield
algorithm: dqn
config: dqn
overrides:
  - task.shield.enabled=true
  - task.shield.mode=mask
search: grid
seeds: [0, 1, 2]
space:
  # [threshold, d]: the default shield, and a stricter one with a 3 m margin
  "task.shield.threshold, task.shield.distance_m": [[0.05, 15.0], [0.02, 18.0]]
evaluation:
  set: v1
max_failures: 2
cpus_per_trial: 1
asha: null
