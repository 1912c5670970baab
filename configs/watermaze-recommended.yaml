# The water maze with the recommended neoRL agent: the paper-style agent of latent-watermaze.yaml
# plus one option, count-based TD step sizes (agent.step_size: count: a (feature, action) row's
# n-th update steps by max(alpha, 1/n)), on the true position (PC) and on the encoder's latent
# space, against the scripted ceiling (chase steers straight at the platform), DQN on the pixels
# and uniform random actions. 5 arms x 20 runs x 15 game min; tuned on seed 100 (4 runs x 6 min,
# see docs/results.md), reported on study seed 7001, never used for tuning.
name: watermaze-recommended
description: >
  Water maze: one hidden, fixed platform; reaching it pays +1 and restarts the agent on the edge.
  neoRL with count-based TD step sizes on the true position (PC) and on the latent space of the
  project's encoder (desire = anticipated reward learned per tile, no desire for the first 3
  game minutes), the scripted ceiling (chase: steer straight at the platform), DQN on the
  32 x 32 pixels and uniform random actions. Escape latency: mean time to the platform of the
  trials that end in the last 10 % of the run; escape_latency.png: latency by trial number.
task: watermaze
runs: 20
minutes: 15
seed: 7001
chunk_runs: 10
env: {}
arms:
  - name: neoRL latent (count steps)
    kind: neorl
    params:
      modality: latent
      encoder: artifacts/watermaze_encoder.pt
      pairs: [[0, 1], [2, 3]]
      desire_after_minutes: 3
      agent: {step_size: count}
  - name: neoRL PC (count steps)
    kind: neorl
    params: {modality: pc, desire_after_minutes: 3, agent: {step_size: count}}
  - name: DQN pixels
    kind: dqn
    params: {observation: pixels}
  - name: chase (ceiling)
    kind: chase
  - name: random
    kind: random
