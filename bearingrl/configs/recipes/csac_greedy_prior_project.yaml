# The continuous SAC as a residual policy around greedy (bearingrl/configs/csac_greedy_prior_project.yaml:
# greedy's scores as an input and its best heading as the actor's prior mean), three seeds, each
# seed's policy the mean of its last 5 checkpoints, scored in the three bearing worlds.
#   bearingrl recipe csac_greedy_prior_project
description: "continuous SAC around greedy's action (greedy prior, shield project mode), bearing sensor, 153,600 frames a seed"
algorithm: csac
config: csac_greedy_prior_project
seeds: [0, 1, 2]
average: 5
worlds: [default, noisy, fast]
validation: suite-v2-val
test: suite-v2
reference: greedy
