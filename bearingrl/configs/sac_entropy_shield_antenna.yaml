# Discrete SAC with the safety shield as a mask (sac_entropy_shield.yaml) in the antenna world
# (suite v2's `antenna`): the pseudo-bearing of a directional antenna (the shipped end-fire
# pattern) over an omnidirectional one, 2 dB noise. The same learner, reward weights, shield,
# budget and update ratio as the bearing-world SAC; only the sensor changes.
#   bearingrl recipe sac_entropy_shield_antenna
base: sac_entropy_shield

env:
  sensor: dir_omni          # z = G_dir(a) - G_omni + e (dB), the pattern endfire2
