# The water maze with the recommended neoRL agent: the paper-style agent of latent-watermaze.yaml
# plus four options (agent.step_size: count, gamma 0.95, exploration_bonus 0.1, velocity_tiles 5),
# on the true position (PC) and on the encoder's latent space (with the agent's own velocity as
# self-motion), against the scripted ceiling (chase steers straight at the platform), DQN on the
# pixels and uniform random actions, and three PC rows that each leave options out (the ablation).
# 8 arms x 20 runs x 15 game min; tuned on arm seeds 100 and 101 with benchmarks/maze_probe.py
# (8 runs x 8-15 min, see docs/results.md), reported on study seed 7001, never used for tuning.
name: watermaze-recommended
description: >
  Water maze: one hidden, fixed platform; reaching it pays +1 and restarts the agent on the edge.
  neoRL (desire = anticipated reward learned per tile, no desire for the first 3 game minutes)
  with count-based TD step sizes, gamma 0.95, a count-based exploration bonus and position x
  velocity tiles, on the true position (PC) and on the latent space of the project's encoder;
  PC rows without some of the options; the scripted ceiling (chase: steer straight at the
  platform), DQN on the 32 x 32 pixels and uniform random actions. Escape latency: mean time to
  the platform of the trials that end in the last 10 % of the run; escape_latency.png: latency
  by trial number.
task: watermaze
runs: 20
minutes: 15
seed: 7001
chunk_runs: 10
env: {}
arms:
  - name: neoRL PC (recommended)
    kind: neorl
    params:
      modality: pc
      desire_after_minutes: 3
      agent: {step_size: count, gamma: 0.95, exploration_bonus: 0.1, velocity_tiles: 5}
  - name: neoRL latent (recommended)
    kind: neorl
    params:
      modality: latent
      pairs: [[0, 1], [2, 3]]
      desire_after_minutes: 3
      agent: {step_size: count, gamma: 0.95, exploration_bonus: 0.1, velocity_tiles: 5}
  - name: neoRL PC, no velocity tiles
    kind: neorl
    params:
      modality: pc
      desire_after_minutes: 3
      agent: {step_size: count, gamma: 0.95, exploration_bonus: 0.1}
  - name: neoRL PC, no exploration bonus
    kind: neorl
    params:
      modality: pc
      desire_after_minutes: 3
      agent: {step_size: count, gamma: 0.95, velocity_tiles: 5}
  - name: neoRL PC, count steps only
    kind: neorl
    params: {modality: pc, desire_after_minutes: 3, agent: {step_size: count}}
  - name: DQN pixels
    kind: dqn
    params: {observation: pixels}
  - name: chase (ceiling)
    kind: chase
  - name: random
    kind: random
