# The shielded, entropy-weighted DQN (dqn_entropy_shield.yaml) trained for the whole scenario
# suite, not one world: every episode of every env draws its own bearing noise (3-12 deg, the
# suite's 5 and 10 inside), target speed (1.2-2.8 m/s, the suite's 1.7 and 2.5 inside) and filter
# mismatch (the filter assumes 0.8-1.25 x the true noise), and the policy reads its filter's own
# settings (task.features.filter_params). The eager simulator (the only backend that takes one
# world per env). docs/experiments/2026-12-15-results-the-scenario-suite.md ("Trained for the suite") has its rows:
#   bearingrl sweep --config dqn_entropy_shield_dr_seeds
base: dqn_entropy_shield

env:
  backend: eager            # randomize needs it: the fused kernel runs one world per batch
  randomize:                # drawn per env at every episode start (docs/model.md, section 8)
    sigma_deg: [3.0, 12.0]
    target_speed_mps: [1.2, 2.8]
    filter_sigma_ratio: [0.8, 1.25]
task:
  features:
    filter_params: true     # "filter_params": the filter's assumed noise and speed range of the episode
