# DQN that learns with the safety shield as an action mask and an entropy-weighted reward: the
# shipped dqn.yaml with eq. 10's entropy term weighted 5x (task.reward: weighted, l1 = 5) and the
# shield on (task.shield: mask, threshold 0.02, d = 18 m: a 3 m margin over the world's 15 m), in
# training and in the exported policy. docs/experiments/2026-12-15-results-the-reward-study-what-an-entropy-heavy-reward.md ("The reward study") has its
# 3-seed rows: bearingrl sweep --config dqn_entropy_shield_seeds (the shield doubles the cost
# of a step; docs/performance.md). Override anything on the command line as for dqn.yaml.
# Only the difference from dqn.yaml is here; `bearingrl train dqn --config dqn_entropy_shield
# --check` prints the whole resolved config and where each value comes from.
base: dqn

task:
  reward: weighted          # l1 H_n + l2 E_n + l3 C; "reward_raw" and every table stay eq. 10 (1, 1, 1)
  reward_params: {l1: 5.0, l2: 1.0, l3: 1.0}
  reward_loc: 4.71          # about the per-step mean under the random policy (5 x 0.556 + 0.950 + 0.977)
  reward_scale: 2.0
  shield:
    enabled: true
    mode: mask              # the greedy action, the exploration and the warm-up keep to the safe actions
    threshold: 0.02         # largest predicted belief mass within distance_m of the next position
    distance_m: 18.0
