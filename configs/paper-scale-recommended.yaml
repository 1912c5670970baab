# The recommended neoRL agent (configs/neorl-recommended.yaml) at the paper's scale: 100 runs x
# 160 game minutes, the same scale as configs/paper-scale-pc-ovc.yaml for the paper's agent.
# Read it with: neorl-torch plot results/paper-scale-recommended --window 10-15 --window 25-30 \
#   --window 55-60 --window 100-105 --window 155-160
name: paper-scale-recommended
description: >
  The recommended neoRL agent (PC+OVC, N5-N13, aversion balance, count steps, gamma 0.95,
  exploration bonus 0.1, velocity tiles 5) at the paper's scale: 100
  independent runs of 160 game minutes each.
runs: 100
minutes: 160
seed: 0
env: {}
arms:
  - name: recommended
    kind: neorl
    params:
      agent:
        modalities: [pc, ovc]
        resolutions: [5, 7, 11, 13]
        aversion_balance: true
        step_size: count
        gamma: 0.95
        exploration_bonus: 0.1
        velocity_tiles: 5
