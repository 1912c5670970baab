# The recommended neoRL agent for WaterWorld (issue 10): the paper's PC+OVC agent with two
# changes, each measured (docs/results.md, "The decline, and the recommended agent"):
# - aversion_balance: where the red creeps' aversion sums beyond the green's attraction (two reds
#   at -1 against one green at +1), it is scaled down to match; the paper's plain sum makes the
#   agent flee the reds that pile up on the board, and its proficiency declines for 160 minutes;
# - resolutions N5 ... N13: without the coarse maps N2 and N3, whose tiles pull to a quarter or a
#   ninth of the arena as hard as a fine tile pulls to the creep.
# and four options that solve the water maze and lift WaterWorld too (docs/results.md, "Round 2:
# the maze solved"; 20 runs x 30 min on report seed 9001: 1.674 R/s at minute 27-30 against 1.036
# for the first two changes alone):
# - step_size: count (a row's n-th TD update steps by max(alpha, 1/n)) and gamma 0.95;
# - exploration_bonus: 0.1 (the greedy choice adds 0.1 / sqrt(1 + n) per action, n the updates of
#   the state's rows: untried actions win, so a self-loop against a wall cannot trap the agent);
# - velocity_tiles: 5 (position x velocity tiles in the OVFs' input; 38.5 MB of weights per run).
# Desire stays an input: set_desire switches it at once (tests/agent/test_policy.py).
# Train it: neorl-torch train --config configs/neorl-recommended.yaml
name: neorl-recommended
runs: 20
minutes: 30
seed: 0
batch_seconds: 0.2
env: {}                    # WaterWorld defaults: 250 px, 50 steps/s, 3 creeps
agent:
  modalities: [pc, ovc]
  resolutions: [5, 7, 11, 13]
  coupling: per-map
  alpha: 0.05
  gamma: 0.95
  epsilon: 0.02
  desire: [1.0, -1.0]      # anticipated reward of green, red
  aversion_balance: true
  step_size: count
  exploration_bonus: 0.1
  velocity_tiles: 5
