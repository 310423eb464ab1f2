# The model cards of the shipped policies (bearingrl zoo). Everything a card shows besides these
# fields comes from the policy file itself (algorithm, frames, trained worlds, shield) or from the
# suite-v2 result files in bearingrl/data/results/suite-v2 (scores).
dqn_entropy_shield_front_back_avg5:
  config: dqn_entropy_shield_front_back
  trains_it: "bearingrl sweep --config dqn_entropy_shield_front_back_seeds (seed 0, chosen among seeds 0-2 on validation), then bearingrl export ... --average 5"
  use_for: "superseded by sac_entropy_shield_front_back_avg5 (the DQN on the same budget: 11 % ahead of greedy on front_back, its seeds disagree on validation)"
sac_entropy_shield_front_back_avg5:
  config: sac_entropy_shield_front_back
  trains_it: "bearingrl sweep --config sac_entropy_shield_front_back_seeds (seed 0, chosen among seeds 0-2 on validation), then bearingrl export ... --average 5"
  use_for: "the front/back sensor at under 1 ms per decision: discrete SAC trained there, 14 % ahead of greedy with fewer near collisions and lost tracks on a fresh test set (the depth-9 tree is further ahead at 0.1-0.3 s; its front_back score is from the second test set, v2b)"
sac_entropy_shield_avg5:
  config: sac_entropy_shield
  trains_it: "bearingrl sweep --config sac_entropy_shield_seeds (seed 1, chosen among seeds 0-2 on validation), then bearingrl export ... --average 5"
  use_for: "the bearing sensor: ahead of greedy's mean error on the default, noisy and fast test sets (0.4-1.3 m), near collisions no worse; ties greedy on front/back; 0.9 ms per decision"
