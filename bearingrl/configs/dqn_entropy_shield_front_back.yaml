# The shielded, entropy-weighted DQN (dqn_entropy_shield.yaml) trained on the boolean front/back
# sensor alone (p = 0.9), the world where greedy leaves the most room (docs/results.md, "A learner
# for the front/back sensor"). Its 3 seeds: bearingrl sweep --config dqn_entropy_shield_front_back_seeds
base: dqn_entropy_shield

env:
  sensor: front_back        # each step says only whether the target is in front or behind, right with p_correct
