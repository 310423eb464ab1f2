# The two-emitter discrete SAC as a residual policy around greedy (bearingrl/configs/sac_greedy_prior_two_targets.yaml:
# greedy's scores as an input and as the prior of the actor's logits), three seeds, each seed's
# policy the mean of its last 5 checkpoints, claimed in the world `two_targets`.
#   bearingrl recipe sac_greedy_prior_two_targets
description: "discrete SAC around greedy's ranking (greedy prior, shield as a mask), two emitters, 153,600 frames a seed"
algorithm: sac
config: sac_greedy_prior_two_targets
seeds: [0, 1, 2]
average: 5
worlds: [two_targets]
validation: suite-v2-hw-val
test: suite-v2-hw
reference: greedy
