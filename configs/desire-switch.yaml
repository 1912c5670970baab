# Desire switches (issue 25, part 1): does re-valuation follow a new desire at once, where the game
# allows it? The recommended neoRL agent learns for 10 game minutes with the paper's desire
# (green +1, red -1), then its desire flips between (-1, +1) and (+1, -1) every minute, 20 times.
# Flipping every minute keeps the board renewable: under red desire the agent avoids greens, so a
# long red phase fills the board with greens and nothing more can be caught (the game renews the
# board only when the last green is taken).
# Measure: python -m neorl_torch.studies.desire_switch OUT (docs/desire-switch.md): the rate of
# the newly desired kind and the latency to its first catch in the 10 s after each switch.
name: desire-switch
description: >
  The recommended neoRL agent with a desire schedule: green +1 / red -1 for 10 minutes, then the
  desire flips between red and green every game minute; the rates and latencies after each flip.
runs: 12
minutes: 30
seed: 555
env: {}
arms:
  - name: neoRL recommended, desire flips every minute
    kind: neorl
    params:
      agent:
        modalities: [pc, ovc]
        resolutions: [5, 7, 11, 13]
        coupling: per-map
        alpha: 0.05
        gamma: 0.95
        epsilon: 0.02
        desire: [1.0, -1.0]
        aversion_balance: true
        step_size: count
        exploration_bonus: 0.1
        velocity_tiles: 5
      desire_schedule:
        - {minute: 10, desire: [-1.0, 1.0]}
        - {minute: 11, desire: [1.0, -1.0]}
        - {minute: 12, desire: [-1.0, 1.0]}
        - {minute: 13, desire: [1.0, -1.0]}
        - {minute: 14, desire: [-1.0, 1.0]}
        - {minute: 15, desire: [1.0, -1.0]}
        - {minute: 16, desire: [-1.0, 1.0]}
        - {minute: 17, desire: [1.0, -1.0]}
        - {minute: 18, desire: [-1.0, 1.0]}
        - {minute: 19, desire: [1.0, -1.0]}
        - {minute: 20, desire: [-1.0, 1.0]}
        - {minute: 21, desire: [1.0, -1.0]}
        - {minute: 22, desire: [-1.0, 1.0]}
        - {minute: 23, desire: [1.0, -1.0]}
        - {minute: 24, desire: [-1.0, 1.0]}
        - {minute: 25, desire: [1.0, -1.0]}
        - {minute: 26, desire: [-1.0, 1.0]}
        - {minute: 27, desire: [1.0, -1.0]}
        - {minute: 28, desire: [-1.0, 1.0]}
        - {minute: 29, desire: [1.0, -1.0]}
