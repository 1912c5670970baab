# The water maze counterpart of neorl-vs-deep-rl.yaml (issue 21): PPO and DQN on the 32 x 32
# pixels beside the recommended neoRL agent on the true position (PC) and on the encoder's latent
# space, the scripted ceiling and uniform random actions. Report seed 4712, never used for tuning.
# The two pixel arms are most of its work (the runner prints its estimate as it starts); on a
# Ray cluster: --backend ray --address HEAD:6379 (docs/cluster.md).
name: watermaze-vs-deep-rl
description: >
  Water maze: one hidden, fixed platform; reaching it pays +1 and restarts the agent on the edge.
  neoRL (recommended options) on place cells and on the encoder's latent space against PPO and
  DQN on the pixels, the scripted ceiling and uniform random actions, at equal game time.
task: watermaze
runs: 20
minutes: 15
seed: 4712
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
  - name: DQN pixels
    kind: dqn
    params: {observation: pixels}
  - name: PPO pixels
    kind: ppo
    params: {observation: pixels}
  - name: chase (ceiling)
    kind: chase
  - name: random
    kind: random
