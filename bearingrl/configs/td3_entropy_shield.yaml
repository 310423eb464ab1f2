# TD3 (td3.yaml) with the discrete SAC's recipe (sac_entropy_shield.yaml): eq. 10's entropy term
# weighted 5x and the safety shield, which for a continuous action replaces an unsafe velocity by
# the nearest safe heading among 24 before the env steps (the replay buffer holds the executed
# action). The same world, features, network shapes and frame budget as the discrete SAC and the
# continuous SAC (csac_entropy_shield.yaml), so the three compare on equal budgets.
base: td3

env:
  n_headings: 24            # the continuous shield's candidate headings (as csac.yaml)
task:
  reward: weighted          # l1 H_n + l2 E_n + l3 C; "reward_raw" and every table stay eq. 10 (1, 1, 1)
  reward_params: {l1: 5.0, l2: 1.0, l3: 1.0}
  reward_loc: 4.71
  reward_scale: 2.0
  shield:
    enabled: true
    mode: replace           # continuous actions: the shield replaces an unsafe action after the policy
    threshold: 0.02
    distance_m: 18.0
