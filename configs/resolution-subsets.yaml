# Which resolutions help the multi-resolution map? The generality study found the best single
# resolutions (PC N7, OVC N13) ahead of the full map N2 ... N13; these arms drop the coarse maps.
# 7 arms x 20 runs x 30 game minutes (about 6 minutes of wall time on 2 cores).
name: resolution-subsets
description: >
  Multi-resolution maps with and without the coarse resolutions N2 and N3, against the best
  single resolutions of the generality study, for PC, OVC and PC+OVC (per-map coupling, the
  default desire-weighted sum with equal weights over resolutions).
runs: 20
minutes: 30
seed: 0
env: {}
arms:
  - {name: PC N2-N13, kind: neorl, params: {agent: {modalities: [pc]}}}
  - {name: PC N5-N13, kind: neorl, params: {agent: {modalities: [pc], resolutions: [5, 7, 11, 13]}}}
  - {name: PC N7, kind: neorl, params: {agent: {modalities: [pc], resolutions: [7]}}}
  - {name: OVC N5-N13, kind: neorl, params: {agent: {modalities: [ovc], resolutions: [5, 7, 11, 13]}}}
  - {name: OVC N13, kind: neorl, params: {agent: {modalities: [ovc], resolutions: [13]}}}
  - {name: PC+OVC N2-N13, kind: neorl, params: {agent: {modalities: [pc, ovc]}}}
  - {name: PC+OVC N5-N13, kind: neorl, params: {agent: {modalities: [pc, ovc], resolutions: [5, 7, 11, 13]}}}
