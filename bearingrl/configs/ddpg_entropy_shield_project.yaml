# DDPG with the discrete SAC's recipe (ddpg_entropy_shield.yaml) and the shield it learns through
# (task.shield.mode: project), as csac_entropy_shield_project.yaml does for the continuous SAC:
# the shield still replaces an unsafe velocity before the env steps and writes its safe candidate
# headings into every observation; the networks read them (model.extra_keys), and the critic reads
# every action through its projection onto the safe set (straight through), in the actor's loss
# and in the target alike (bearingrl/algorithms/ddpg.py).
base: ddpg_entropy_shield

task:
  shield:
    mode: project           # replace at collection and evaluation + the safe headings for the actor's loss
model:
  extra_keys: [action_mask] # the safe candidate headings (24 + the null action) as an input
