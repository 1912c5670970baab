# A short check on the water maze of the WaterWorld agent options (issue 10, configs/
# decline-ablation.yaml): does each option that the maze can read help or hurt there? The aversion
# options have nothing to act on in the maze (no aversive elements; the config refuses them).
# neoRL PC (true position), anticipated-reward desire, no desire for the first 3 game minutes, as
# in configs/latent-watermaze.yaml. 3 arms x 10 runs x 15 game minutes, seed 9001.
name: decline-ablation-maze
description: >
  Water maze, neoRL PC as in latent-watermaze.yaml, with the WaterWorld options the maze reads:
  the recommended resolutions N5-N13 and replay of the last batch.
task: watermaze
runs: 10
minutes: 15
seed: 9001
env: {}
arms:
  - name: PC N2-N13
    kind: neorl
    params: {modality: pc, desire_after_minutes: 3}
  - name: PC N5-N13
    kind: neorl
    params: {modality: pc, desire_after_minutes: 3, agent: {resolutions: [5, 7, 11, 13]}}
  - name: PC replay 1
    kind: neorl
    params: {modality: pc, desire_after_minutes: 3, agent: {replay_batches: 1}}
