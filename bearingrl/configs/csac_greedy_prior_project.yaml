# The continuous SAC that reads greedy's scores (csac_greedy_scores_project.yaml) as a residual
# policy around greedy: the actor's mean is greedy's best heading at 95 % of full speed plus what the
# network writes (pre-tanh; algo.greedy_prior_speed, bearingrl/algorithms/csac.py GreedyPriorMean),
# so the policy starts at greedy's action and learns a finer correction to it. The same learner,
# reward, shield, budget and update ratio.
#   bearingrl recipe csac_greedy_prior_project
base: csac_greedy_scores_project

algo:
  greedy_prior_speed: 0.95  # the prior's speed, a fraction of full speed (atanh(1) is infinite)
