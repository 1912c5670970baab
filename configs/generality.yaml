# The paper's first experiment (generality across NRES modalities): PC and OVC, each with single
# resolutions N2 ... N13 and the multi-resolution map. 14 arms x 20 runs x 15 game minutes.
# Paper scale: --runs 100 --minutes 160 (see the README for the measured wall time).
name: generality
description: >
  Generality: neoRL navigating by place cells (PC) or by object vector cells (OVC), each with a
  single resolution N2 ... N13 or the multi-resolution map (N2, N3, N5, N7, N11, N13).
runs: 20
minutes: 15
seed: 0
env: {}
arms:
  - {name: PC N2,  kind: neorl, params: {agent: {modalities: [pc], resolutions: [2]}}}
  - {name: PC N3,  kind: neorl, params: {agent: {modalities: [pc], resolutions: [3]}}}
  - {name: PC N5,  kind: neorl, params: {agent: {modalities: [pc], resolutions: [5]}}}
  - {name: PC N7,  kind: neorl, params: {agent: {modalities: [pc], resolutions: [7]}}}
  - {name: PC N11, kind: neorl, params: {agent: {modalities: [pc], resolutions: [11]}}}
  - {name: PC N13, kind: neorl, params: {agent: {modalities: [pc], resolutions: [13]}}}
  - {name: PC multi-res, kind: neorl, params: {agent: {modalities: [pc]}}}
  - {name: OVC N2,  kind: neorl, params: {agent: {modalities: [ovc], resolutions: [2]}}}
  - {name: OVC N3,  kind: neorl, params: {agent: {modalities: [ovc], resolutions: [3]}}}
  - {name: OVC N5,  kind: neorl, params: {agent: {modalities: [ovc], resolutions: [5]}}}
  - {name: OVC N7,  kind: neorl, params: {agent: {modalities: [ovc], resolutions: [7]}}}
  - {name: OVC N11, kind: neorl, params: {agent: {modalities: [ovc], resolutions: [11]}}}
  - {name: OVC N13, kind: neorl, params: {agent: {modalities: [ovc], resolutions: [13]}}}
  - {name: OVC multi-res, kind: neorl, params: {agent: {modalities: [ovc]}}}
