# The sensor-and-noise DQN (bearingrl/configs/dqn_entropy_shield_sensor_noise.yaml) with the
# target speed in its training mix too (docs/experiments/2026-12-15-results-the-scenario-suite.md, "The scenario suite", the target speed in the mix):
# every episode of every env also draws its target speed from 1.2-2.8 m/s (the suite's 1.7 and
# 2.5 inside; the filter's prior speed range follows it). Seeds 0-2, each trial scored by the
# mean of its last 5 checkpoints' weights, with its shield, on the 100 episodes of v1; the suite
# rows come from `bearingrl compare --eval-set suite`. One run alone:
#   bearingrl train dqn --config dqn_entropy_shield_sensor_noise "env.randomize.target_speed_mps=[1.2, 2.8]"
#   bearingrl sweep --config dqn_entropy_shield_sensor_noise_speed_seeds && bearingrl sweep-report dqn_entropy_shield_sensor_noise_speed_seeds
name: dqn_entropy_shield_sensor_noise_speed_seeds
algorithm: dqn
config: dqn_entropy_shield_sensor_noise
overrides:
  - "env.randomize.target_speed_mps=[1.2, 2.8]"
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v1
  average: 5
max_failures: 2
cpus_per_trial: 1
asha: null
