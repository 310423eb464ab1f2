# The two-emitter discrete SAC that reads greedy's scores (sac_greedy_scores_two_targets.yaml) as a
# residual policy around greedy: the actor's logits are greedy's scores (in units of 0.01 eq. 10
# reward) times algo.greedy_prior_scale plus what the network writes (bearingrl/algorithms/sac.py,
# MaskedLogits), so the policy starts at greedy's ranking and learns a correction to it. The same
# learner, reward, shield, budget and update ratio.
#   bearingrl train sac --config sac_greedy_prior_two_targets
base: sac_greedy_scores_two_targets

algo:
  greedy_prior_scale: 2.0   # logit per score unit
