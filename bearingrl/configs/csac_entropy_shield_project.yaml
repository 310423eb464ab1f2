# Continuous SAC with the discrete SAC's recipe (csac_entropy_shield.yaml) and a shield it learns
# through (task.shield.mode: project): the shield still replaces an unsafe velocity before the env
# steps, and it also writes its safe candidate headings into every observation; the actor reads
# them (model.extra_keys) and its loss pays algo.safety_weight per squared unit of distance from
# its action to that action's projection onto the safe set, so it learns to propose what runs.
base: csac_entropy_shield

task:
  shield:
    mode: project           # replace at collection and evaluation + the safe headings for the actor's loss
model:
  extra_keys: [action_mask] # the safe candidate headings (24 + the null action) as an input
algo:
  safety_weight: 1.0
