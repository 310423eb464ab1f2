# The two-emitter discrete SAC (sac_entropy_shield_two_targets.yaml) that also reads the greedy
# planner's scores: the expected eq. 10 reward of each of the 25 discrete actions, averaged over
# the emitters, centred over the actions (task.features.greedy_scores; bearingrl/envs/features.py,
# GreedyScores). The same learner, reward, shield, budget and update ratio; one input more.
#   bearingrl recipe sac_greedy_scores_two_targets
base: sac_entropy_shield_two_targets

task:
  features:
    greedy_scores: true     # "greedy_scores" [25]: one-step look-ahead per action, as an input
