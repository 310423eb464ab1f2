# The two-emitter discrete SAC that reads greedy's scores (bearingrl/configs/sac_greedy_scores_two_targets.yaml)
# on twice the frames (307,200 a seed): three seeds, each seed's policy the mean of its last 5
# checkpoints, claimed in the world `two_targets`.
#   bearingrl recipe sac_greedy_scores_two_targets_2x
description: "discrete SAC with the shield as a mask and greedy's scores as an input, two emitters, 307,200 frames a seed"
algorithm: sac
config: sac_greedy_scores_two_targets
overrides: [collector.total_frames=307200]
seeds: [0, 1, 2]
average: 5
worlds: [two_targets]
validation: suite-v2-hw-val
test: suite-v2-hw
reference: greedy
