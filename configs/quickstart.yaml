# What `make run` runs: a small real study, about 5 minutes on 2 CPU cores.
# neoRL (PC+OVC, multi-resolution) against a scripted chase-the-nearest-green controller and
# uniform random actions, 8 runs per arm, 5 game minutes per run.
name: quickstart
description: >
  A small real study: the neoRL PC+OVC agent learning from scratch, against uniform random
  actions (the floor) and a scripted chase-the-nearest-green controller (the ceiling).
runs: 8
minutes: 5
seed: 0
env: {}
arms:
  - name: neoRL PC+OVC
    kind: neorl
    params:
      agent: {modalities: [pc, ovc]}
  - name: random
    kind: random
  - name: chase
    kind: chase
