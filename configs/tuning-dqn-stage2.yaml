# DQN NRES's second-stage search (issue 21, section 2): one change at a time around the winner of
# the first stage (configs/tuning-dqn.yaml, the DQN NRES grid: lr 5e-4, action repeat 2,
# train_every 4, dueling head, shared OVC block; 0.461 +- 0.090 R/s on this seed), over the
# options the first stage never searched: the discount (0.98 per game step is linear Q's tuned
# value, the same unit: DQN's gamma is per game step too, a decision of 2 steps discounts by
# gamma^2), a learning rate below the first grid's edge, the target network's pace, the replay's
# size (5,000 decisions = 10,000 game steps = 3.3 game minutes; 100,000 never fills in 15), and
# the network's width and depth. The arms run in this order (the most telling first); after the
# replay of 5,000 won, the order was changed to try 2,000 and 10,000 next (docs/dqn-tuning.md
# says which settings ran in the time there was). 8 runs x 15 game minutes per setting on tuning seed 1, as the
# first stage; the control re-measures the winner on fresh worlds (each arm's worlds derive from
# its name), free of the first stage's winner's curse.
# This is a budget beyond the other arms' (up to 11 more settings): a favour to deep RL, said so in
# docs/tuning.md.
# Run: neorl-torch study configs/tuning-dqn-stage2.yaml --workers 1
#  read: neorl-torch plot results/tuning-dqn-stage2 --window 10-15
name: tuning-dqn-stage2
description: >
  DQN NRES second stage: around the first stage's winner (lr 5e-4, action repeat 2, train_every
  4, dueling, shared OVC block), one change at a time: gamma, a lower learning rate, soft target
  rate, replay size (2,000 to 100,000 decisions), width and depth. 8 runs x 15 game minutes per setting, tuning seed 1.
runs: 8
minutes: 15
seed: 1
env: {}
arms:
  - name: DQN NRES s2 control
    kind: dqn
    params: &winner {observation: nres, share_ovc: true, lr: 0.0005, action_repeat: 2,
                     train_every: 4, dueling: true}
  - name: DQN NRES s2 gamma=0.98
    kind: dqn
    params: {<<: *winner, gamma: 0.98}
  - name: DQN NRES s2 lr=0.00025
    kind: dqn
    params: {<<: *winner, lr: 0.00025}
  - name: DQN NRES s2 buffer_size=5000
    kind: dqn
    params: {<<: *winner, buffer_size: 5000}
  - name: DQN NRES s2 buffer_size=2000
    kind: dqn
    params: {<<: *winner, buffer_size: 2000}
  - name: DQN NRES s2 buffer_size=10000
    kind: dqn
    params: {<<: *winner, buffer_size: 10000}
  - name: DQN NRES s2 tau=0.02
    kind: dqn
    params: {<<: *winner, tau: 0.02}
  - name: DQN NRES s2 gamma=0.95
    kind: dqn
    params: {<<: *winner, gamma: 0.95}
  - name: DQN NRES s2 tau=0.001
    kind: dqn
    params: {<<: *winner, tau: 0.001}
  - name: DQN NRES s2 depth=1
    kind: dqn
    params: {<<: *winner, depth: 1}
  - name: DQN NRES s2 hidden=256
    kind: dqn
    params: {<<: *winner, hidden: 256}
