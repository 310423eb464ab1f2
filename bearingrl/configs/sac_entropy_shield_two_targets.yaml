# Discrete SAC with the safety shield as a mask (sac_entropy_shield.yaml) in the two-emitter world
# (suite v2's `two_targets`): two emitters, each on its own channel with the bearing sensor. The
# same learner, reward weights, shield, budget and update ratio as the bearing-world SAC; only the
# world changes. Its inputs grow with K: the belief features are 11 per emitter (22), the shield
# bounds the expected number of emitters within distance_m.
#   bearingrl recipe sac_entropy_shield_two_targets
base: sac_entropy_shield

env:
  n_emitters: 2             # one belief per emitter; reward and tracking error are the means over them
