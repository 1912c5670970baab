# The headline comparison (issue 21): the paper's neoRL agent and the recommended one against
# deep RL (DQN and PPO, each on the flat vector observation and on the NRES features neoRL
# reads), linear Q-learning on the NRES features, uniform random actions and the scripted
# chase controller (the ceiling): one agent per run, the same 30 game minutes for every arm.
# The learning arms' settings are the winners of their tuning grids (24 settings x 8 runs x 15
# game minutes on tuning seed 1: configs/tuning-*.yaml, docs/tuning.md); this study runs on
# report seed 4711, never used for tuning. Read it with
#   neorl-torch plot results/neorl-vs-deep-rl --window 10-15 --window 25-30
name: neorl-vs-deep-rl
description: >
  neoRL (the paper's PC+OVC and the recommended agent) against DQN and PPO on the vector
  observation and on the NRES features, linear Q-learning on the NRES features, uniform random
  actions and the chase controller, at equal game time; 20 runs x 30 game minutes, report seed.
runs: 20
minutes: 30
seed: 4711
env: {}
arms:
  - name: neoRL PC+OVC
    kind: neorl
    params: {agent: {modalities: [pc, ovc]}}
  - name: neoRL recommended
    kind: neorl
    params:
      agent: {modalities: [pc, ovc], resolutions: [5, 7, 11, 13], aversion_balance: true,
              step_size: count, gamma: 0.95, exploration_bonus: 0.1, velocity_tiles: 5}
  - name: DQN vector
    kind: dqn
    params: {observation: vector}
  - name: DQN NRES
    kind: dqn
    params: {observation: nres, share_ovc: true}
  # the winner of DQN NRES's grid (docs/tuning.md): action repeat 2, a dueling head
  - name: DQN NRES tuned
    kind: dqn
    params: {observation: nres, share_ovc: true, action_repeat: 2, dueling: true}
  # DQN NRES's second stage (configs/tuning-dqn-stage2.yaml, docs/dqn-tuning.md): the grid
  # winner with a replay of 5,000 decisions (3.3 game minutes at action repeat 2), the first
  # setting to beat the grid winner
  - name: DQN NRES tuned (stage 2)
    kind: dqn
    params: {observation: nres, share_ovc: true, action_repeat: 2, dueling: true,
             buffer_size: 5000}
  # the second stage's best final R/s on the tuning seed: a replay of 10,000 decisions
  - name: DQN NRES tuned (stage 2, replay 10000)
    kind: dqn
    params: {observation: nres, share_ovc: true, action_repeat: 2, dueling: true,
             buffer_size: 10000}
  - name: PPO vector
    kind: ppo
    params: {observation: vector}
  # the winner of PPO NRES's grid (20 of its 24 settings run, docs/tuning.md) is its defaults
  - name: PPO NRES
    kind: ppo
    params: {observation: nres}
  - name: linear Q NRES
    kind: linear-q
  - name: random
    kind: random
  - name: chase
    kind: chase
