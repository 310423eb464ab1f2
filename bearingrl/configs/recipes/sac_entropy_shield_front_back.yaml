# The front/back-sensor discrete SAC (pretrained:sac_entropy_shield_front_back_avg5): the same
# learner trained with the one-bit sensor (bearingrl/configs/sac_entropy_shield_front_back.yaml),
# each seed's policy the mean of its last 5 checkpoints, claimed in the front_back world; its
# test set is the third front_back set (the first two had been looked at by earlier choices).
#   bearingrl recipe sac_entropy_shield_front_back
description: "discrete SAC with the safety shield as a mask, front/back sensor, 153,600 frames a seed"
algorithm: sac
config: sac_entropy_shield_front_back
seeds: [0, 1, 2, 3, 4]
average: 5
worlds: [front_back]
validation: suite-v2-val
test: suite-v2c
reference: greedy
