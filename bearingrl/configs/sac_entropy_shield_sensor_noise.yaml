# Discrete SAC (sac.yaml) with the sensor-and-noise DQN's task (dqn_entropy_shield_sensor_noise.yaml):
# eq. 10's entropy term weighted 5x, the shield as an action mask, and a training mix of worlds:
# every episode of every env draws its bearing noise from 4-11 deg and, with probability 0.3,
# the front/back sensor (p = 0.9); the policy reads which sensor it has (task.features.sensor_type).
# The same world mix, features, network shapes, budget and update ratio as that DQN, so the two
# compare on equal budgets. The eager simulator (the only backend that takes one world per env).
base: sac_entropy_shield

env:
  backend: eager            # randomize needs it: the fused kernel runs one world per batch
  randomize:                # drawn per env at every episode start (docs/model.md, section 8)
    front_back_prob: [0.3, 0.3]  # a share 0.3 of the episodes with the front/back sensor
    sigma_deg: [4.0, 11.0]  # the true bearing noise (deg), drawn per episode
task:
  features:
    sensor_type: true       # "sensor_type": 1.0 where the episode's sensor is the front/back one
