# The shielded, entropy-weighted DQN (dqn_entropy_shield.yaml) trained on a mix of sensors: every
# episode of every env gets the boolean front/back sensor (p = 0.9) with probability 0.3 and the
# bearing sensor otherwise (env.randomize.front_back_prob), and the policy reads which one its
# filter has (task.features.filter_params, third column). The world is the default one otherwise.
# The eager simulator (the only backend that takes one sensor per env). docs/results.md
# ("Trained on a sensor mix") has its rows:
#   bearingrl sweep --config dqn_entropy_shield_sensor_mix_seeds
base: dqn_entropy_shield

env:
  backend: eager            # randomize needs it: the fused kernel runs one world per batch
  randomize:                # drawn per env at every episode start (docs/model.md, section 8)
    front_back_prob: [0.3, 0.3]  # a share 0.3 of the episodes with the front/back sensor
task:
  features:
    filter_params: true     # "filter_params": the filter's assumed noise, speed range and sensor of the episode
