# The antenna discrete SAC: the bearing-world recipe (sac_entropy_shield) trained with the
# pseudo-bearing sensor (bearingrl/configs/sac_entropy_shield_antenna.yaml), three seeds, each
# seed's policy the mean of its last 5 checkpoints, claimed in the world `antenna`.
#   bearingrl recipe sac_entropy_shield_antenna
description: "discrete SAC with the safety shield as a mask, pseudo-bearing antenna sensor, 153,600 frames a seed"
algorithm: sac
config: sac_entropy_shield_antenna
seeds: [0, 1, 2]
average: 5
worlds: [antenna]
validation: suite-v2-hw-val
test: suite-v2-hw
reference: greedy
