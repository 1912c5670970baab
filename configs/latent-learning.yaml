# Tolman and Honzik in silico (latent learning): agents that get no desire (neoRL) or no reward
# (DQN) for the first 10 game minutes, then do, against agents rewarded from the start.
# 4 arms x 20 runs x 30 game minutes.
name: latent-learning
description: >
  Latent learning (Tolman and Honzik, 1930, in silico): neoRL with desire from the start, neoRL
  with no desire for the first 10 game minutes (it acts at random, its OVFs keep learning) and
  desire switched on after, DQN rewarded from the start, and DQN rewarded only after the same
  10 minutes. The curves are the game's true reward in every phase.
runs: 20
minutes: 30
seed: 0
env: {}
arms:
  - name: neoRL desire from start
    kind: neorl
    params: {agent: {modalities: [pc, ovc]}}
  - name: neoRL desire after 10 min
    kind: neorl
    params: {agent: {modalities: [pc, ovc]}, desire_after_minutes: 10}
  - name: DQN reward from start
    kind: dqn
    params: {observation: vector}
  - name: DQN reward after 10 min
    kind: dqn
    params: {observation: vector, reward_after_minutes: 10}
