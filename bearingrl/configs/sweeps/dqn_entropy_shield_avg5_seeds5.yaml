# Five seeds (0-4) of dqn_entropy_shield_avg5_seeds (docs/results.md, "Two more seeds"): the same
# learner and scoring; seeds 3 and 4 were added after the three-seed result, to test it.
#   bearingrl sweep --config dqn_entropy_shield_avg5_seeds5 && bearingrl sweep-report dqn_entropy_shield_avg5_seeds5
name: dqn_entropy_shield_avg5_seeds5
algorithm: dqn
config: dqn_entropy_shield
overrides: []
search: grid
space:
  seed: [0, 1, 2, 3, 4]
evaluation:
  set: v1
  average: 5
max_failures: 2
cpus_per_trial: 1
asha: null
