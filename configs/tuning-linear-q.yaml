# One tuning budget for every learning arm (issue 21): 24 settings x 8 runs x 15 game minutes on
# tuning seed 1, the best setting chosen by final R/s (mean over the last 10 % of the run), then
# reported on seeds never used for tuning (configs/neorl-vs-deep-rl.yaml). This file: linear
# Q-learning on the NRES features (shared OVC block) over its step size, discount and exploration
# rate. Read it with: neorl-torch plot results/tuning-linear-q
name: tuning-linear-q
description: >
  Linear Q-learning on the NRES features with the game's reward over alpha x gamma x epsilon;
  8 runs x 15 game minutes per setting on tuning seed 1.
runs: 8
minutes: 15
seed: 1
env: {}
arms:
  - name: linear Q NRES
    kind: linear-q
    params: {share_ovc: true}
    grid:
      alpha: [0.2, 0.4, 0.8]
      gamma: [0.95, 0.98, 0.99, 0.995]
      epsilon: [0.02, 0.05]
