# The belief-encoder ablation (docs/experiments/2026-12-18-results-belief-encoders-on-equal-budgets.md, "Belief encoders, on equal budgets"): the
# shielded, entropy-weighted DQN (bearingrl/configs/dqn_entropy_shield.yaml) with four ways of
# reading the belief, 3 seeds each, every trial on the same budget (76,800 frames, 19,200
# updates of 512) and scored on the 100 episodes of evaluation set v1 with its shield. Every
# arm also reads the seeker pose and the 11 belief features; the arms differ in what they add:
#   features: nothing (model.grid_encoder=none, the shipped setting)
#   cnn:      the 25 x 25 belief histogram through the CNN
#   ego_cnn:  the same histogram resampled in the seeker's frame (heading-rotated, seeker-centred)
#   set:      64 particles of the belief (deterministic systematic draw, seeker frame) through DeepSets
#   bearingrl sweep --config dqn_encoders && bearingrl sweep-report dqn_encoders
name: dqn_encoders
algorithm: dqn
config: dqn_entropy_shield
overrides:
  - collector.total_frames=76800
search: grid
seeds: [0, 1, 2]
space:
  "model.grid_encoder, task.features.egocentric, task.features.particle_set":
    [[none, false, 0], [cnn, false, 0], [cnn, true, 0], [set, false, 64]]
evaluation:
  set: v1
max_failures: 2
cpus_per_trial: 1
asha: null
