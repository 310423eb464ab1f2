# The front/back-sensor DQN (pretrained:dqn_entropy_shield_front_back_avg5, superseded by the
# discrete SAC of sac_entropy_shield_front_back): the shielded, entropy-weighted DQN trained with
# the one-bit sensor (bearingrl/configs/dqn_entropy_shield_front_back.yaml), three seeds as the
# shipped file had, each seed's policy the mean of its last 5 checkpoints, claimed in the
# front_back world and tested on the third front_back test set, as the SAC that replaced it.
#   bearingrl recipe dqn_entropy_shield_front_back
description: "DQN with the safety shield as a mask, front/back sensor, 153,600 frames a seed"
algorithm: dqn
config: dqn_entropy_shield_front_back
seeds: [0, 1, 2]
average: 5
worlds: [front_back]
validation: suite-v2-val
test: suite-v2c
reference: greedy
