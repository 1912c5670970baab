# WaterWorld: the recommended agent of neorl-recommended.yaml with and without the four options
# that solve the water maze (agent.step_size: count, gamma 0.95, exploration_bonus 0.1,
# velocity_tiles 5). The options were tuned on the maze (arm seeds 100, 101) and checked on
# WaterWorld on study seed 100 (8 runs x 10 min); reported here on study seed 9001, the report
# seed of decline-ablation.yaml (same worlds), never used for tuning.
name: recommended-options
description: >
  WaterWorld, PC+OVC at N5-N13 with aversion balance (the recommended agent), with and without
  the maze's options: count-based TD step sizes, gamma 0.95, a count-based exploration bonus and
  position x velocity tiles.
runs: 20
minutes: 30
seed: 9001
chunk_runs: 10
env: {}
arms:
  - name: neoRL recommended (N5-N13, aversion balance)
    kind: neorl
    params: {agent: {resolutions: [5, 7, 11, 13], aversion_balance: true}}
  - name: neoRL recommended + maze options
    kind: neorl
    params:
      agent:
        resolutions: [5, 7, 11, 13]
        aversion_balance: true
        step_size: count
        gamma: 0.95
        exploration_bonus: 0.1
        velocity_tiles: 5
