# TD3 with the shield it learns through (bearingrl/configs/td3_entropy_shield_project.yaml), five
# seeds, each seed's policy the mean of its last 5 checkpoints, scored in the three bearing worlds:
# the project mode of DDPG and the continuous SAC, on the fastest continuous learner.
#   bearingrl recipe td3_entropy_shield_project
description: "TD3 with the shield it learns through (project mode), bearing sensor, 153,600 frames a seed"
algorithm: td3
config: td3_entropy_shield_project
seeds: [0, 1, 2, 3, 4]
average: 5
worlds: [default, noisy, fast]
validation: suite-v2-val
test: suite-v2
reference: greedy
