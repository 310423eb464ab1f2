# The sensor-mix DQN (dqn_entropy_shield_sensor_mix.yaml) reading only which sensor its episode
# has (task.features.sensor_type), not the filter's noise and speed: those two columns of
# filter_params are constant in this training world, so on the noisy and fast scenarios they
# are inputs the network never saw vary (docs/experiments/2026-12-15-results-the-scenario-suite.md, "Trained on a sensor mix"). Every
# episode of every env gets the front/back sensor (p = 0.9) with probability 0.3, the bearing
# sensor otherwise; the world is the default one otherwise. Its 3 seeds:
#   bearingrl sweep --config dqn_entropy_shield_sensor_flag_seeds
base: dqn_entropy_shield_sensor_mix

task:
  features:
    filter_params: false
    sensor_type: true       # "sensor_type": 1.0 where the episode's sensor is the front/back one
