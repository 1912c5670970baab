# neoRL agent with place cells and object vector cells, multi-resolution (N2 ... N13), per-map
# coupling: the paper's PC+OVC agent (compositionality experiment). 20 runs x 15 game minutes.
name: pc-ovc
runs: 20
minutes: 15
seed: 0
batch_seconds: 0.2
env: {}                    # WaterWorld defaults: 250 px, 50 steps/s, 3 creeps
agent:
  modalities: [pc, ovc]
  resolutions: [2, 3, 5, 7, 11, 13]
  coupling: per-map
  alpha: 0.05
  gamma: 0.99
  epsilon: 0.02
  desire: [1.0, -1.0]      # anticipated reward of green, red
