# Discrete SAC (sac.yaml) with the shielded, entropy-weighted DQN's task (dqn_entropy_shield.yaml):
# eq. 10's entropy term weighted 5x and the safety shield as an action mask, in the default
# world. The same world, features, network shapes, budget and update ratio as that DQN, so the
# two compare on equal budgets (docs/experiments/2026-12-22-results-discrete-sac-in-the-bearing-worlds-chosen-on.md, "Discrete SAC in the bearing worlds").
base: sac

task:
  reward: weighted          # l1 H_n + l2 E_n + l3 C; "reward_raw" and every table stay eq. 10 (1, 1, 1)
  reward_params: {l1: 5.0, l2: 1.0, l3: 1.0}
  reward_loc: 4.71          # about the per-step mean under the random policy (5 x 0.556 + 0.950 + 0.977)
  reward_scale: 2.0
  shield:
    enabled: true
    mode: mask              # the argmax, the sampled action and the warm-up keep to the safe actions
    threshold: 0.02         # largest predicted belief mass within distance_m of the next position
    distance_m: 18.0
