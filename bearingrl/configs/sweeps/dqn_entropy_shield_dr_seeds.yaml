# The 3-seed sweep behind the domain-randomized, shielded, entropy-weighted DQN of docs/results.md
# ("Trained for the suite"): bearingrl/configs/dqn_entropy_shield_dr.yaml, seeds 0-2, each
# trial's final policy (with its shield) scored on the 100 episodes of evaluation set v1.
#   bearingrl sweep --config dqn_entropy_shield_dr_seeds && bearingrl sweep-report dqn_entropy_shield_dr_seeds
name: dqn_entropy_shield_dr_seeds
algorithm: dqn
config: dqn_entropy_shield_dr
overrides: []
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v1
max_failures: 2
cpus_per_trial: 1
asha: null
