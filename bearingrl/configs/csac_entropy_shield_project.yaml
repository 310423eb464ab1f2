# Continuous SAC with the discrete SAC's recipe (csac_entropy_shield.yaml) and a shield it learns
# through (task.shield.mode: project): the shield still replaces an unsafe velocity before the env
# steps, and it also writes its safe candidate headings into every observation; the networks read
# them (model.extra_keys), and the critics read every action through its projection onto the
# safe set (straight through), in the actor's loss and in the targets alike, so they are only
# asked about actions that run (bearingrl/algorithms/csac.py).
base: csac_entropy_shield

task:
  shield:
    mode: project           # replace at collection and evaluation + the safe headings for the actor's loss
model:
  extra_keys: [action_mask] # the safe candidate headings (24 + the null action) as an input
algo:
  safety_weight: 0.0       # > 0: also pay for the distance from the actor's action to its projection
