# The collision-weight trade-off of the shipped TD3 (docs/results.md, "The collision-weight
# trade-off"), three seeds per weight, the same design as dqn_collision: the weighted reward
# with l3 = 1, 5, 10, 30, its centre re-set to the collision term's mean under the random policy
# (reward_loc = 2.5 + (l3 - 1) * 0.98). The report's tradeoff.png is the trade-off curve.
#   bearingrl sweep --config td3_collision && bearingrl sweep-report td3_collision
name: td3_collision
algorithm: td3
config: td3
overrides:
  - task.reward=weighted
  - "task.reward_params={l1: 1.0, l2: 1.0, l3: 1.0}"
search: grid
seeds: [0, 1, 2]
space:
  # keys that change together: one setting per [l3, reward_loc] pair
  "task.reward_params.l3, task.reward_loc": [[1.0, 2.5], [5.0, 6.42], [10.0, 11.32], [30.0, 30.92]]
evaluation:
  set: v1
max_failures: 2
cpus_per_trial: 1
asha: null
