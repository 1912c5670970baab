# What `make run` runs: a small real study, about 2 to 3 minutes on 2 CPU cores.
# neoRL (the paper's PC+OVC agent, and the recommended agent of configs/neorl-recommended.yaml)
# against DQN and linear Q-learning on the same NRES features, uniform random actions (the floor)
# and the scripted chase controller (the ceiling): 6 arms x 8 runs x 10 game minutes.
name: quickstart
description: >
  A small real study: the neoRL PC+OVC agent learning from scratch (as in the paper, and the
  recommended agent: aversion balance, resolutions N5-N13, count steps, gamma 0.95, exploration
  bonus, velocity tiles), side by side with DQN and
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
  - name: neoRL recommended
    kind: neorl
    params:
      agent: {modalities: [pc, ovc], resolutions: [5, 7, 11, 13], aversion_balance: true,
              step_size: count, gamma: 0.95, exploration_bonus: 0.1, velocity_tiles: 5}
  - name: DQN NRES
    kind: dqn
    params: {observation: nres}
  - name: linear Q NRES
    kind: linear-q
  - name: random
    kind: random
  - name: chase
    kind: chase
