# The PPO arm's tuning grid (issue 21's one budget for every learning arm: at least 24 settings x
# 8 runs x 15 game minutes per arm kind, on tuning seed 1), on the NRES features and on the flat
# vector observation. Per observation two grids around the defaults (docs/ppo.md):
#   - the update: lr x rollout_steps x epochs x entropy_coef (3 x 2 x 2 x 2 = 24 settings);
#   - the input and the returns: action_repeat x gae_lambda x hidden (3 x 2 x 2 = 12 settings).
# 72 arms x 8 runs x 15 game minutes (8,640 game run-minutes); run it with
#   neorl-torch study configs/tuning-ppo.yaml --workers N   (or --backend ray --address ...)
# and read it with: neorl-torch plot results/tuning-ppo --window 10-15
name: tuning-ppo
description: >
  PPO's tuning grids on WaterWorld, NRES and vector observations; 8 runs x 15 game minutes per
  setting on seed 1. grid.md lists every setting and, per option, each value's mean over the
  others.
runs: 8
minutes: 15
seed: 1
env: {}
arms:
  - name: PPO NRES
    kind: ppo
    params: {observation: nres}
    grid:
      lr: [0.0003, 0.001, 0.003]
      rollout_steps: [160, 640]
      epochs: [4, 10]
      entropy_coef: [0.0, 0.01]
  - name: PPO NRES input
    kind: ppo
    params: {observation: nres}
    grid:
      action_repeat: [2, 5, 10]
      gae_lambda: [0.9, 0.95]
      hidden: [64, 128]
  - name: PPO vector
    kind: ppo
    params: {observation: vector}
    grid:
      lr: [0.0003, 0.001, 0.003]
      rollout_steps: [160, 640]
      epochs: [4, 10]
      entropy_coef: [0.0, 0.01]
  - name: PPO vector input
    kind: ppo
    params: {observation: vector}
    grid:
      action_repeat: [2, 5, 10]
      gae_lambda: [0.9, 0.95]
      hidden: [64, 128]
