# The model cards of the shipped policies (bearingrl zoo). Everything a card shows besides these
# fields comes from the policy file itself (algorithm, frames, trained worlds, shield) or from the
# suite-v2 result files in bearingrl/data/results/suite-v2 (scores).
dqn_entropy_shield_front_back_avg5:
  config: dqn_entropy_shield_front_back
  trains_it: "bearingrl recipe dqn_entropy_shield_front_back (3 seeds, chosen on validation, every seed tested on the third front_back test set; 14 min on a 2-core AMD EPYC): its seed 0, chosen again, has exactly this file's weights"
  seed_group: {source: dqn-fb-group-test, group: recipe}
  use_for: "superseded by sac_entropy_shield_front_back_avg5 (the DQN on the same budget: this network 12.5 % ahead of greedy on the third front_back test set, but its recipe's three seeds are not shown ahead, -1.92 to +0.20 m)"
sac_entropy_shield_front_back_avg5:
  config: sac_entropy_shield_front_back
  trains_it: "bearingrl recipe sac_entropy_shield_front_back (5 seeds, chosen on validation, every seed tested on the third front_back test set; 37 min on a 2-core AMD EPYC beside other jobs): its seed 0, chosen again, has exactly this file's weights"
  seed_group: {source: fb-group-test, group: sac_entropy_shield_front_back}
  use_for: "the front/back sensor at 1.2 ms per decision: discrete SAC trained there, 17 % ahead of greedy (every seed of its recipe 13-18 %) with fewer near collisions and lost tracks on the third front_back test set (the depth-9 tree with it at its root, mcts:iterations=20:depth=9:backend=fused+prior:pretrained:sac_entropy_shield_front_back_avg5, is 24 % ahead on that set at 3.7 ms)"
sac_entropy_shield_avg5:
  config: sac_entropy_shield
  trains_it: "bearingrl recipe sac_entropy_shield (5 seeds, chosen on validation, every seed tested; 48 min on a 2-core AMD EPYC): its seed 1, chosen again, has exactly this file's weights"
  seed_group: {source: sac-group-test, group: sac_entropy_shield}
  use_for: "the bearing sensor: ahead of greedy's mean error on the default, noisy and fast test sets (0.4-1.3 m), as every seed of its recipe is; fewer near collisions in the default and noisy worlds, in the fast one not shown no worse (its recipe's seeds: more); ties greedy on front/back; 0.7 ms per decision"
sac_entropy_shield_antenna_avg5:
  config: sac_entropy_shield_antenna
  trains_it: "bearingrl recipe sac_entropy_shield_antenna (3 seeds, chosen on validation, every seed tested on v2_antenna; 18-22 min a seed on a 2-core AMD EPYC beside other jobs): this file is its chosen seed 1's averaged network"
  seed_group: {source: sac-antenna-group-test, group: recipe}
  use_for: "the pseudo-bearing antenna sensor (dir_omni, endfire2): 11.78 m against greedy's 23.03 on the antenna test set (every seed of its recipe 9-11 m ahead), but more near-collision steps than greedy (1.21 against 0.07 %: greedy keeps its distance by flying away from the target)"
