# The bearing-sensor discrete SAC (pretrained:sac_entropy_shield_avg5): the shielded,
# entropy-weighted task of bearingrl/configs/sac_entropy_shield.yaml, five seeds, each seed's
# policy the mean of its last 5 checkpoints, claimed in the three bearing worlds.
#   bearingrl recipe sac_entropy_shield
description: "discrete SAC with the safety shield as a mask, bearing sensor, 153,600 frames a seed"
algorithm: sac
config: sac_entropy_shield
seeds: [0, 1, 2, 3, 4]
average: 5
worlds: [default, noisy, fast]
validation: suite-v2-val
test: suite-v2
reference: greedy
