# TD3 with the discrete SAC's recipe (td3_entropy_shield.yaml) and the shield it learns through
# (task.shield.mode: project), as ddpg_entropy_shield_project.yaml does for DDPG: the shield
# still replaces an unsafe velocity before the env steps and writes its safe candidate headings
# into every observation; the networks read them (model.extra_keys), and each critic reads every
# action through its projection onto the safe set (straight through), in the critics' loss, the
# target's smoothed next action and the actor's loss alike (bearingrl/algorithms/td3.py).
base: td3_entropy_shield

task:
  shield:
    mode: project           # replace at collection and evaluation + the safe headings for the losses
model:
  extra_keys: [action_mask] # the safe candidate headings (24 + the null action) as an input
