# What `make run` runs: a small real study, about 2 to 3 minutes on 2 CPU cores.
# neoRL (PC+OVC, multi-resolution) against DQN and linear Q-learning on the same NRES features,
# uniform random actions (the floor) and the scripted chase controller (the ceiling):
# 5 arms x 8 runs x 10 game minutes.
name: quickstart
description: >
  A small real study: the neoRL PC+OVC agent learning from scratch, side by side with DQN and
  linear Q-learning on the NRES features, uniform random actions (the floor) and a scripted
  chase-the-nearest-green controller (the ceiling). 8 runs per arm, 10 game minutes each.
runs: 8
minutes: 10
seed: 0
env: {}
arms:
  - name: neoRL PC+OVC
    kind: neorl
    params:
      agent: {modalities: [pc, ovc]}
  - name: DQN NRES
    kind: dqn
    params: {observation: nres}
  - name: linear Q NRES
    kind: linear-q
  - name: random
    kind: random
  - name: chase
    kind: chase
