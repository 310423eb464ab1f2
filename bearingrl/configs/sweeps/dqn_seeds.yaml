# The 3-seed sweep behind the shipped DQN row of docs/results.md: the shipped dqn config, seeds 0-2,
# each trial's final policy scored on the 100 episodes of evaluation set v1.
#   bearingrl sweep --config dqn_seeds && bearingrl sweep-report dqn_seeds
# Its cost per trial: docs/sweeps.md, trials per hour.
name: dqn_seeds
algorithm: dqn
config: dqn                   # a shipped training config (or a path)
overrides: []
search: grid
seeds: [0, 1, 2]
evaluation:
  set: v1                     # the packaged fixed evaluation set (100 episodes)
max_failures: 2               # a crashing trial is retried twice, from its last checkpoint
cpus_per_trial: 1             # with threads: 1 in the config; two trials at a time on two cores
asha: null                    # never early-stop a seed sweep: every seed must reach the same budget
