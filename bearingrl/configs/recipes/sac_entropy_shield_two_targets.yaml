# The two-emitter discrete SAC: the bearing-world recipe (sac_entropy_shield) trained in the
# two-emitter world (bearingrl/configs/sac_entropy_shield_two_targets.yaml), three seeds, each
# seed's policy the mean of its last 5 checkpoints, claimed in the world `two_targets`.
#   bearingrl recipe sac_entropy_shield_two_targets
description: "discrete SAC with the safety shield as a mask, two emitters, 153,600 frames a seed"
algorithm: sac
config: sac_entropy_shield_two_targets
seeds: [0, 1, 2]
average: 5
worlds: [two_targets]
validation: suite-v2-hw-val
test: suite-v2-hw
reference: greedy
