# The continuous SAC with the shield it learns through and greedy's scores as an input
# (bearingrl/configs/csac_greedy_scores_project.yaml), five seeds, each seed's policy the mean of
# its last 5 checkpoints, scored in the three bearing worlds.
#   bearingrl recipe csac_greedy_scores_project
description: "continuous SAC with the shield it learns through and greedy's scores as an input, bearing sensor, 153,600 frames a seed"
algorithm: csac
config: csac_greedy_scores_project
seeds: [0, 1, 2, 3, 4]
average: 5
worlds: [default, noisy, fast]
validation: suite-v2-val
test: suite-v2
reference: greedy
