# One tuning budget for every learning arm (issue 21): 24 settings x 8 runs x 15 game minutes on
# tuning seed 1, the best setting chosen by final R/s (mean over the last 10 % of the run), then
# reported on seeds never used for tuning (configs/neorl-vs-deep-rl.yaml). This file: the
# recommended neoRL agent (configs/neorl-recommended.yaml) over its step size, discount and
# exploration rate. Its siblings: tuning-linear-q.yaml, tuning-dqn.yaml, tuning-ppo.yaml.
# Read it with: neorl-torch plot results/tuning-neorl   (grid.md: every setting, and per option
# each value's mean over the others)
name: tuning-neorl
description: >
  The recommended neoRL agent (PC+OVC, N5-N13, aversion balance, count step sizes, exploration
  bonus, position x velocity tiles) over alpha x gamma x epsilon; 8 runs x 15 game minutes per
  setting on tuning seed 1.
runs: 8
minutes: 15
seed: 1
env: {}
arms:
  - name: neoRL recommended
    kind: neorl
    params:
      agent:
        modalities: [pc, ovc]
        resolutions: [5, 7, 11, 13]
        aversion_balance: true
        step_size: count
        exploration_bonus: 0.1
        velocity_tiles: 5
    grid:
      agent.alpha: [0.02, 0.05, 0.1]
      agent.gamma: [0.9, 0.95, 0.98, 0.99]
      agent.epsilon: [0.01, 0.02]
