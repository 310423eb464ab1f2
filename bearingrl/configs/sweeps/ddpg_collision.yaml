# The collision-weight trade-off of the shipped DDPG (docs/results.md, "The collision-weight
# trade-off"), three seeds per weight, the design of dqn_collision and td3_collision: the weighted
# reward with l3 = 1, 5, 10, 30, its centre re-set to the collision term's mean under the random
# policy (reward_loc = 2.5 + (l3 - 1) * 0.98). The report's tradeoff.png is the trade-off curve.
#   bearingrl sweep --config ddpg_collision && bearingrl sweep-report ddpg_collision
name: ddpg_collision
algorithm: ddpg
config: ddpg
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
