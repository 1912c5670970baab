# Latent-space NRES in a Morris water maze (on the WaterWorld engine): neoRL on the latent space
# of a convolutional autoencoder trained in the project on frames of random exploration (the
# platform is hidden and never drawn; desire is the anticipated reward learned per tile), against
# neoRL on the true position (PC, same desire), DQN on the pixels and uniform random actions.
# 4 arms x 10 runs x 15 game minutes. The latent arm reads the encoder shipped in the package
# (neorl_torch/envs/shipped_encoder.py; `encoder: PATH` would train one of its own there).
name: latent-watermaze
description: >
  Water maze: one hidden, fixed platform; reaching it pays +1 and restarts the agent on the edge.
  neoRL navigating the latent space of an encoder trained in the project (pairs of latent
  dimensions tiled at N2..N13, tile bounds calibrated once and frozen, desire = anticipated
  reward learned per tile) against neoRL on the true position (PC, the same desire), DQN on the
  32 x 32 pixels, and uniform random actions. Escape latency: mean time to the platform of the
  trials that end in the last 10 % of the run.
task: watermaze
runs: 10
minutes: 15
seed: 0
env: {}
arms:
  # Both neoRL arms explore without desire for the first 3 game minutes (latent learning: the
  # OVFs and the anticipated-reward map learn meanwhile); DQN explores with its epsilon schedule
  # (1.0 -> 0.05 over the same 3 minutes).
  - name: neoRL latent
    kind: neorl
    params:
      modality: latent
      pairs: [[0, 1], [2, 3]]
      desire_after_minutes: 3
  - name: neoRL PC (true position)
    kind: neorl
    params: {modality: pc, desire_after_minutes: 3}
  - name: DQN pixels
    kind: dqn
    params: {observation: pixels}
  - name: random
    kind: random
