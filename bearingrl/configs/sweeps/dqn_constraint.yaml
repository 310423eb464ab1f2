# The Lagrangian on the near-collision rate (task.constraint, docs/training.md) on the shipped
# DQN (eq. 10, no shield): the near-collision share of steps held to 1 % and to 0.5 %, three
# seeds each. Beside the collision-weight sweep (dqn_collision: the weight fixed by hand) and the
# shield (dqn_shield) in docs/experiments/2026-12-21-results-the-collision-weight-trade-off-and-a-lagrangian.md, "The collision-weight trade-off".
#   bearingrl sweep --config dqn_constraint && bearingrl sweep-report dqn_constraint
name: dqn_constraint
algorithm: dqn
config: dqn
overrides:
  - task.constraint.enabled=true
  - task.constraint.lr=50.0
search: grid
seeds: [0, 1, 2]
space:
  task.constraint.target_rate: [0.01, 0.005]
evaluation:
  set: v1
max_failures: 2
cpus_per_trial: 1
asha: null
