# The sensor-flag DQN (dqn_entropy_shield_sensor_flag.yaml) with the bearing noise in the mix
# too: every episode of every env draws its bearing noise from 4-11 deg (the suite's 5 and 10
# inside; the filter assumes the true noise) and, with probability 0.3, the front/back sensor
# (p = 0.9). The policy reads only which sensor it has (task.features.sensor_type), not the
# noise: it sees the noise through the belief it makes. Its 3 seeds:
#   bearingrl sweep --config dqn_entropy_shield_sensor_noise_seeds
base: dqn_entropy_shield_sensor_flag

env:
  randomize:
    sigma_deg: [4.0, 11.0]  # the true bearing noise (deg), drawn per episode
