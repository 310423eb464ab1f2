# Five seeds (0-4) of dqn_entropy_shield_sensor_noise_seeds (docs/results.md, "The bearing noise
# in the mix too"): the same learner and scoring; seeds 3 and 4 were added after the three-seed
# result, to test it. (A trial whose folder already holds its evaluation is not run again, so
# copying the three-seed sweep's trial folders into this sweep's trials/ first trains seeds 3
# and 4 only.)
#   bearingrl sweep --config dqn_entropy_shield_sensor_noise_seeds5 && bearingrl sweep-report dqn_entropy_shield_sensor_noise_seeds5
name: dqn_entropy_shield_sensor_noise_seeds5
algorithm: dqn
config: dqn_entropy_shield_sensor_noise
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
