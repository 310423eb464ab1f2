# DDPG with the discrete SAC's recipe (bearingrl/configs/ddpg_entropy_shield.yaml: the weighted
# reward, the belief features, the shield replacing an unsafe velocity, 153,600 frames), five
# seeds, each seed's policy the mean of its last 5 checkpoints, scored in the three bearing worlds:
# the report's first continuous learner at the algorithm level, beside TD3 and the continuous SAC.
#   bearingrl recipe ddpg_entropy_shield
description: "DDPG with the safety shield replacing unsafe velocities, bearing sensor, 153,600 frames a seed"
algorithm: ddpg
config: ddpg_entropy_shield
seeds: [0, 1, 2, 3, 4]
average: 5
worlds: [default, noisy, fast]
validation: suite-v2-val
test: suite-v2
reference: greedy
