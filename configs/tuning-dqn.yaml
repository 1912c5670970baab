# DQN's tuning grid (issue 21, section 2: one tuning budget for every learning arm): at least 24
# settings x 8 runs x 15 game minutes per arm, on the tuning seed 1; the winner is the setting
# with the highest final R/s (last 10 %, every grid's measure: docs/tuning.md), then reported
# on seeds never used for tuning.
# 72 settings in three grids (docs/dqn-tuning.md, "The tuning grid"):
#   DQN NRES options:  the options beyond the basic loss, at the other defaults (24)
#   DQN NRES:          the training settings around a shared OVC block (24; measured, docs/tuning.md)
#   DQN vector:        the options on the flat observation (24)
# Settings with prioritized: true run the torchrl loop (the lean loop has no prioritized replay
# and says so), about 4 times dearer than the others; the runner's estimate does not know that.
# Run: neorl-torch study configs/tuning-dqn.yaml --workers 2
#  (or --backend ray --address HEAD:6379); read: neorl-torch plot results/tuning-dqn --window 10-15
name: tuning-dqn
description: >
  DQN's tuning grid: on the NRES features the options beyond the basic loss (shared OVC block,
  n-step returns, dueling head, prioritized replay) and the training settings (learning rate,
  action repeat, gradient steps per game step, width); on the flat vector observation the
  options and the learning rate. 8 runs x 15 game minutes per setting, tuning seed 1.
runs: 8
minutes: 15
seed: 1
env: {}
arms:
  - name: DQN NRES options
    kind: dqn
    params: {observation: nres}
    grid:
      share_ovc: [false, true]
      n_step: [1, 3, 5]
      dueling: [false, true]
      prioritized: [false, true]
  - name: DQN NRES
    kind: dqn
    params: {observation: nres, share_ovc: true}
    grid:
      lr: [0.0005, 0.001, 0.002]
      action_repeat: [2, 5]
      train_every: [2, 4]
      dueling: [false, true]
  - name: DQN vector
    kind: dqn
    params: {observation: vector}
    grid:
      n_step: [1, 3, 5]
      dueling: [false, true]
      prioritized: [false, true]
      lr: [0.0005, 0.001]
