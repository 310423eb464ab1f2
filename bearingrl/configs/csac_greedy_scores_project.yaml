# The continuous SAC with the shield it learns through (csac_entropy_shield_project.yaml) that also
# reads the greedy planner's scores: the expected eq. 10 reward of each of the 25 discrete headings
# (the null action last), centred over them (task.features.greedy_scores; bearingrl/envs/features.py,
# GreedyScores). The same learner, reward, shield, budget and update ratio; one input more.
#   bearingrl recipe csac_greedy_scores_project
base: csac_entropy_shield_project

task:
  features:
    greedy_scores: true     # "greedy_scores" [25]: one-step look-ahead per heading, as an input
