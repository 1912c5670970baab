# The decline of neoRL in WaterWorld and the recommended agent (issue 10): every agent option
# against the paper's agent, the recommended agent without each of its changes, and the two
# NRES baselines it must beat, on seeds never used for tuning (tuning used seed 100).
# 12 arms x 20 runs x 30 game minutes. Read it with:
#   neorl-torch plot results/decline-ablation --window 0-5 --window 5-10 --window 10-15 \
#     --window 15-20 --window 20-25 --window 25-30
name: decline-ablation
description: >
  neoRL PC+OVC as in the paper, with each new option of the agent alone, the recommended agent
  (aversion balance, resolutions N5-N13) and it without each change, against linear Q-learning
  and DQN on the same NRES features. 20 runs x 30 game minutes, seed 9001.
runs: 20
minutes: 30
seed: 9001
env: {}
arms:
  - {name: paper PC+OVC, kind: neorl, params: {agent: {modalities: [pc, ovc]}}}
  - name: recommended
    kind: neorl
    params: {agent: {modalities: [pc, ovc], resolutions: [5, 7, 11, 13], aversion_balance: true}}
  - name: recommended without balance
    kind: neorl
    params: {agent: {modalities: [pc, ovc], resolutions: [5, 7, 11, 13]}}
  - name: recommended with N2 N3
    kind: neorl
    params: {agent: {modalities: [pc, ovc], aversion_balance: true}}
  - name: recommended + replay 1
    kind: neorl
    params:
      agent: {modalities: [pc, ovc], resolutions: [5, 7, 11, 13], aversion_balance: true,
              replay_batches: 1}
  - name: paper + resolution weights
    kind: neorl
    params: {agent: {modalities: [pc, ovc], resolution_weights: [0.25, 0.5, 1, 1, 1, 1]}}
  - name: paper + aversion radius 120
    kind: neorl
    params: {agent: {modalities: [pc, ovc], aversion_radius: 120}}
  - name: paper + aversion radius 60
    kind: neorl
    params: {agent: {modalities: [pc, ovc], aversion_radius: 60}}
  - name: paper + replay 1
    kind: neorl
    params: {agent: {modalities: [pc, ovc], replay_batches: 1}}
  - name: paper desire red -0.5
    kind: neorl
    params: {agent: {modalities: [pc, ovc], desire: [1.0, -0.5]}}
  - {name: linear Q NRES, kind: linear-q}
  - {name: DQN NRES, kind: dqn, params: {observation: nres}}
