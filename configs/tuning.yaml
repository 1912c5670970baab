# How the neoRL agent's defaults (alpha 0.05, gamma 0.99 per game step, epsilon 0.02) were chosen
# (docs/tuning.md): a grid of step sizes, discounts and exploration rates for PC+OVC, and a
# smaller one for PC and OVC alone. 32 arms x 20 runs x 15 game minutes (9,600 game run-minutes):
# hours on 2 cores; on a cluster: neorl-torch study configs/tuning.yaml --backend ray --address ...
# Read it with: neorl-torch plot results/tuning --window 10-15   (the table's measure)
name: tuning
description: >
  The neoRL tuning table as one study: PC+OVC over alpha x gamma x epsilon, PC and OVC over
  alpha x gamma; 20 runs x 15 game minutes per setting. grid.md lists every setting and, per
  option, each value's mean over the others.
runs: 20
minutes: 15
seed: 0
env: {}
arms:
  - name: PC+OVC
    kind: neorl
    params:
      agent: {modalities: [pc, ovc]}
    grid:
      agent.alpha: [0.03, 0.05, 0.1]
      agent.gamma: [0.95, 0.98, 0.99, 0.995]
      agent.epsilon: [0.01, 0.02]
  - name: PC
    kind: neorl
    params:
      agent: {modalities: [pc], epsilon: 0.02}
    grid:
      agent.alpha: [0.05, 0.1]
      agent.gamma: [0.98, 0.99]
  - name: OVC
    kind: neorl
    params:
      agent: {modalities: [ovc], epsilon: 0.02}
    grid:
      agent.alpha: [0.05, 0.1]
      agent.gamma: [0.98, 0.99]
