# The paper's scale for its main agent: multi-resolution PC+OVC (per-map, defaults), 100 runs x
# 160 game minutes. About 23 minutes of wall time on 2 CPU cores (see the README).
name: paper-scale-pc-ovc
description: >
  The neoRL PC+OVC agent at the paper's scale: 100 independent runs of 160 game minutes each.
runs: 100
minutes: 160
seed: 0
env: {}
arms:
  - name: PC+OVC
    kind: neorl
    params: {agent: {modalities: [pc, ovc]}}
