# The two-emitter discrete SAC with greedy's scores (sac_greedy_scores_two_targets.yaml), each
# emitter's instead of their mean (task.features.greedy_scores_per_emitter: 2 x 25 inputs), so the
# policy can weigh the emitters itself. The same learner, reward, shield, budget and update ratio.
#   bearingrl train sac --config sac_greedy_scores_per_emitter_two_targets
base: sac_greedy_scores_two_targets

task:
  features:
    greedy_scores_per_emitter: true   # "greedy_scores" [50]: emitter 0's 25 scores, then emitter 1's
