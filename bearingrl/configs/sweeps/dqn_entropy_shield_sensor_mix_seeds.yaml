# The 3-seed sweep behind the sensor-mix DQN of docs/experiments/2026-12-15-results-the-scenario-suite.md ("Trained on a sensor mix"):
# bearingrl/configs/dqn_entropy_shield_sensor_mix.yaml, seeds 0-2, each trial scored by the mean
# of its last 5 checkpoints' weights (as the shipped learner), with its shield, on the 100
# episodes of evaluation set v1; the suite rows come from `bearingrl compare --eval-set suite`.
#   bearingrl sweep --config dqn_entropy_shield_sensor_mix_seeds && bearingrl sweep-report dqn_entropy_shield_sensor_mix_seeds
name: dqn_entropy_shield_sensor_mix_seeds
algorithm: dqn
config: dqn_entropy_shield_sensor_mix
overrides: []
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v1
  average: 5
max_failures: 2
cpus_per_trial: 1
asha: null
