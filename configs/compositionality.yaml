# The paper's second experiment (compositionality across modalities): multi-resolution PC, OVC
# and PC+OVC. 3 arms x 20 runs x 30 game minutes. Paper scale: --runs 100 --minutes 160.
name: compositionality
description: >
  Compositionality: multi-resolution neoRL agents navigating by place cells (PC), object vector
  cells (OVC), and both at once (PC+OVC), which doubles the NRES states to consider.
runs: 20
minutes: 30
seed: 0
env: {}
arms:
  - {name: PC,     kind: neorl, params: {agent: {modalities: [pc]}}}
  - {name: OVC,    kind: neorl, params: {agent: {modalities: [ovc]}}}
  - {name: PC+OVC, kind: neorl, params: {agent: {modalities: [pc, ovc]}}}
