# The continuous SAC with the shield it learns through (bearingrl/configs/csac_entropy_shield_project.yaml:
# the discrete SAC's recipe on the velocity action, the critics valuing every action through its
# projection onto the shield's safe set), five seeds, each seed's policy the mean of its last 5
# checkpoints, scored in the three bearing worlds.
#   bearingrl recipe csac_entropy_shield_project
description: "continuous SAC with the shield it learns through (project mode), bearing sensor, 153,600 frames a seed"
algorithm: csac
config: csac_entropy_shield_project
seeds: [0, 1, 2, 3, 4]
average: 5
worlds: [default, noisy, fast]
validation: suite-v2-val
test: suite-v2
reference: greedy
