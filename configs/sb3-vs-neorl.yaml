# Stable-Baselines3 beside neoRL (issue 26): SB3's PPO and DQN, trained by their own loops through
# the arm kind sb3 (neorl_torch/studies/sb3_arm.py; the sb3 extra), scored as every arm is
# (reward per 0.2 s of game time, the same worlds (seed, r), the same game minutes), against the
# paper's neoRL PC+OVC agent, the recommended neoRL agent and the project's own DQN.
# Matched settings: every learner decides every 5 game steps (0.1 s) and sees the same vector
# observation (normalised as the project's DQN's); SB3's gamma is 0.95 per decision, the project
# DQN's 0.99 per game step (0.951 per decision); SB3 DQN gets the project DQN's network (2 x 128),
# learning rate, batch, learning start (200 decisions), soft target updates (tau 0.005) and a
# replay that holds a whole 30-minute run (18,000 decisions).
# Small version: neorl-torch study configs/sb3-vs-neorl.yaml --runs 4 --minutes 3 --workers 2
name: sb3-vs-neorl
description: >
  Stable-Baselines3 PPO and DQN (their own training loops, scored through the sb3 arm kind)
  against the paper's neoRL PC+OVC agent, the recommended neoRL agent and the project's DQN on
  the vector observation, at equal game time on the same worlds.
runs: 20
minutes: 30
seed: 0
env: {}
arms:
  - name: neoRL PC+OVC
    kind: neorl
    params: {agent: {modalities: [pc, ovc]}}
  - name: neoRL recommended
    kind: neorl
    params:
      agent:
        modalities: [pc, ovc]
        resolutions: [5, 7, 11, 13]
        aversion_balance: true
        step_size: count
        gamma: 0.95
        exploration_bonus: 0.1
        velocity_tiles: 5
  - name: DQN vector
    kind: dqn
    params: {observation: vector}
  - name: PPO vector
    kind: ppo
    params: {observation: vector}
  - name: SB3 PPO vector
    kind: sb3
    params:
      algorithm: PPO
      observation: vector
      action_repeat: 5
      # 512-decision rollouts: 35 updates in a 30-minute run (SB3's 2,048 would give 8, and
      # none inside a 3-minute one)
      algorithm_kwargs: {n_steps: 512, batch_size: 64, gamma: 0.95}
  # SB3's PPO at the project PPO's settings (baselines/ppo.py Args, the "PPO vector" arm above),
  # for the agreement check: 640-step rollouts = 128 decisions, 4 minibatches of 32, 4 epochs,
  # lr 1e-3 (Adam eps 1e-5 in both), gamma 0.99 per game step = 0.99^5 per decision, GAE lambda
  # 0.95, clip 0.2, entropy 0.01, value 0.5, gradient norm 0.5, separate 2 x 64 ReLU networks.
  - name: SB3 PPO vector (matched)
    kind: sb3
    params:
      algorithm: PPO
      observation: vector
      action_repeat: 5
      algorithm_kwargs:
        n_steps: 128
        batch_size: 32
        n_epochs: 4
        learning_rate: 0.001
        gamma: 0.9509900499
        gae_lambda: 0.95
        clip_range: 0.2
        ent_coef: 0.01
        vf_coef: 0.5
        max_grad_norm: 0.5
        policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}, activation_fn: ReLU}
  - name: SB3 DQN vector
    kind: sb3
    params:
      algorithm: DQN
      observation: vector
      action_repeat: 5
      algorithm_kwargs:
        learning_rate: 0.0005
        buffer_size: 20_000
        learning_starts: 200
        batch_size: 64
        gamma: 0.95
        tau: 0.005
        target_update_interval: 1
        train_freq: 1
        exploration_fraction: 0.1
        exploration_final_eps: 0.05
        policy_kwargs: {net_arch: [128, 128]}
