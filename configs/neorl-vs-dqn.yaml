# neoRL PC+OVC against deep RL and other baselines on the same WaterWorld and the same budget of
# game time: DQN on the (normalised) vector observation, DQN on the NRES features the neoRL agent
# reads, linear Q-learning on those features with the game's reward, uniform random actions, and
# the scripted chase-the-nearest-green controller (the ceiling). 6 arms x 20 runs x 30 game min.
name: neorl-vs-dqn
description: >
  neoRL (PC+OVC, multi-resolution, per-map) against DQN on the vector observation, DQN on the
  NRES one-hot features, linear Q-learning on the NRES features with the game's reward, uniform
  random actions and a scripted chase-the-nearest-green controller, at equal game time.
runs: 20
minutes: 30
seed: 0
env: {}
arms:
  - name: neoRL PC+OVC
    kind: neorl
    params: {agent: {modalities: [pc, ovc]}}
  - name: DQN vector
    kind: dqn
    params: {observation: vector}
  - name: DQN NRES
    kind: dqn
    params: {observation: nres}
  - name: linear Q NRES
    kind: linear-q
  - name: random
    kind: random
  - name: chase
    kind: chase
