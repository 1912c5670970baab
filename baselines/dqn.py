# DQN baseline on the batched WaterWorld (and water maze) with torchrl: R independent Q-networks.
"""DQN (Mnih et al. 2015) on WaterWorld, R independent runs batched as one torchrl pipeline.

Arm kind ``dqn``. Every run is its own agent: its own Q-network, target network, replay data and
exploration, in its own world. The R networks are one ``MultiAgentMLP(share_params=False)``
(parameters stacked ``[R, ...]``, evaluated with one vmapped call: ``[R, D] -> [R, A]`` when acting,
``[N, R, D] -> [N, R, A]`` when learning). The replay storage is ``[N, R]`` (one item = one step of
all R worlds), so every sample gives each run its own minibatch of its own transitions; the loss
(torchrl ``DQNLoss``, ``reduction="none"``) is averaged over samples and summed over runs, so each
run's gradient is exactly its own (Adam is element-wise, and no gradient clipping couples runs).

The task is continuing (``done`` is never set): every transition bootstraps. The learner sees the
game reward, or 0 until ``reward_after_minutes`` (latent learning, E3); the reported proficiency is
always the true game reward.

Observations (``observation``):

- ``vector``: the flat observation [4 + 5C], normalised: positions / W, agent velocity / its
  maximum speed, creep velocity / creep maximum speed, kind (+1 green, -1 red) as is.
- ``nres``: the NRES features the neoRL PC+OVC agent reads: the multi-resolution place-cell map
  of the agent's position (377 one-hot features, 6 active) and, for each creep slot, the
  multi-resolution object-vector map of agent - creep (3 x 377, 6 active each), concatenated to
  1508 inputs. An OVC block is signed by its creep's anticipated reward (+1 green, -1 red): the
  neoRL agent weights each OVC stream by that reward (its desire); without it nothing in the input
  tells green from red. Built from :mod:`neorl_torch.nres.modalities` feature indices.
- ``pixels`` (task ``watermaze`` only; see "Water maze" below): the maze's 32 x 32 grey image.

``vector`` and ``nres`` read WaterWorld's creeps and run on task ``waterworld`` only; ``pixels``
runs on task ``watermaze`` only (a ConfigError names ``params.observation`` otherwise).

Defaults (DQN literature, scaled to 15-minute runs of 45 000 game steps, then tuned): Adam
lr 5e-4, gamma 0.99 per game step, Huber loss, double DQN, soft target update tau 0.005 per
gradient step, replay 100 000 transitions per run (never full in 15 minutes), batch 64 per run,
learning from game step 1000, one gradient step every 4 game steps, MLP 2 x 128 ReLU, epsilon
linear 1.0 -> 0.05 over 3 game minutes, and each decision held for 5 game steps (0.1 s): at 50
steps/s one action changes the velocity by 62.5 px/s, a small part of typical speeds of a few
hundred px/s, so per-step action values hardly differ (the action-gap problem that frame skip
answers in Atari DQN). The learner sees one transition per decision, with the reward discounted
over its 5 steps and gamma^5 between decisions. On nres the first layer (1508 x 128 weights per
run, about 37 % of its rows read by a minibatch) learns lazily (``first_layer: lazy``,
:mod:`~neorl_torch.baselines.dqn_lazy`): lazy Adam, the update of ``torch.optim.SparseAdam``, moves
only the rows the minibatch reads, and their soft target updates are caught up in closed form
when the rows are read; ``first_layer: exact`` runs dense Adam over every row. On 2 x 20 runs of
10 game minutes the two gave the same final R/s and curves within their intervals; the lazy one
learns 1.4 times faster per CPU-second (``docs/dqn-tuning.md``).

How the defaults were chosen (tuning runs, speed, results with the defaults, on WaterWorld and
on the water maze): ``docs/dqn-tuning.md``.

Water maze (``task: watermaze``, ``observation: pixels``). The env is
:class:`~neorl_torch.envs.watermaze.WaterMazeTorchEnv`; the input is its ``pixels`` image
[1, 32, 32] (cues on the walls and the agent; the platform is never drawn), one frame, so the
velocity is not observed (as for the neoRL latent arm). The R networks
(:class:`~neorl_torch.baselines.dqn_networks.PixelQNetwork`) are, per run: conv 4x4 stride 2 with
``conv_channels`` (8) channels, conv 4x4 stride 2 with 2 x as many (16), ReLU after each (32 -> 16
-> 8), a ``conv_hidden`` (64) unit ReLU layer and the 4 action values; both convolutions of all runs
are one grouped convolution (groups = R, in channels_last layout, 1.5-3x faster on CPU than the
default), the dense layers one ``MultiAgentMLP``.
Reaching the platform ends a trial (the agent restarts on the edge), so it is a terminal
transition for the learner (no bootstrap across the restart); a timeout is not (time is not in
the image): it bootstraps from the image where the agent arrived, before the restart
(``pre_reset``). Images are stored in the replay as uint8 (1 KiB each), and the storage holds at
most the chunk's decisions (20 minutes at action_repeat 5: 12 000 per run, 240 MiB at R = 10).
The other settings are the WaterWorld defaults. Reported: "green" = platform reaches per 0.2 s
batch, "red" = 0, and ``metrics["escape_latency_s"]``: per run, the mean escape latency of the
trials that end in the last 10 % of game time (as the neoRL arm), NaN if none.

The code, one concept a module: the parameters and their checks
(:mod:`~neorl_torch.baselines.dqn_config`), the reference loop read top to bottom
(:mod:`~neorl_torch.baselines.dqn_reference`: torchrl's Collector, ``DQNLoss`` and
``ReplayBuffer``), its compiled twin (:mod:`~neorl_torch.baselines.dqn_lean`, with
:mod:`~neorl_torch.baselines.dqn_step` and :mod:`~neorl_torch.baselines.dqn_lazy`), acting
(:mod:`~neorl_torch.baselines.dqn_policy`), what the replay stores
(:mod:`~neorl_torch.baselines.dqn_transitions`, :mod:`~neorl_torch.baselines.dqn_replay`), the
networks (:mod:`~neorl_torch.baselines.dqn_networks`) and saved agents with their file format
(:mod:`~neorl_torch.baselines.dqn_saved`). This module is the arm's face: :func:`run` picks the
loop, :func:`main` is the script, and the names other code uses are re-exported here.
"""

from __future__ import annotations

import torch

from neorl_torch.baselines.common import (
    args_from_request,
    parse_args,
    run_script,
    runs_compiled_loop,
)
from neorl_torch.baselines.dqn_config import (
    ACTION_REPEATS,
    FIRST_LAYERS,
    MAX_DEPTH,
    MAX_WIDTH,
    OBSERVATIONS,
    PARAMS,
    Args,
    check_observation,
    validate_dqn,
)
from neorl_torch.baselines.dqn_lean import (
    LEAN_MISSING,
    LeanFallbackWarning,
    LeanQ,
    lean_supported,
    run_lean,
)
from neorl_torch.baselines.dqn_networks import PixelQNetwork, QNetwork
from neorl_torch.baselines.dqn_policy import ActionRepeat, EpsilonGreedy, linear_schedule
from neorl_torch.baselines.dqn_reference import (
    DQNLearner,
    actor_runs,
    first_rows_shape,
    make_env,
    make_q_network,
    run_reference,
)
from neorl_torch.baselines.dqn_saved import (
    PENDING,
    PRIORITY_ENTRY,
    REPLAY,
    REPLAY_ENTRIES,
    SavedDQN,
    dqn_payloads,
    learner_state,
    pending_tensors,
    replay_items,
    replay_tensors,
    saved_config,
)
from neorl_torch.baselines.dqn_transitions import decisions, n_step_returns, replay_capacity
from neorl_torch.train.chunks import ArmResult, ChunkRequest
from neorl_torch.train.recorder import Recorder

__all__ = [
    "ACTION_REPEATS", "FIRST_LAYERS", "LEAN_MISSING", "MAX_DEPTH", "MAX_WIDTH", "OBSERVATIONS",
    "PARAMS", "PENDING", "PRIORITY_ENTRY", "REPLAY", "REPLAY_ENTRIES", "ActionRepeat", "Args",
    "ChunkRequest", "DQNLearner", "EpsilonGreedy", "LeanFallbackWarning", "LeanQ",
    "PixelQNetwork", "QNetwork", "Recorder", "SavedDQN", "actor_runs", "check_observation",
    "decisions", "dqn_payloads", "first_rows_shape", "lean_supported", "learner_state",
    "linear_schedule", "main", "make_env", "make_q_network", "n_step_returns",
    "pending_tensors", "replay_capacity", "replay_items", "replay_tensors", "run", "run_lean",
    "run_reference", "saved_config", "validate_dqn",
]


def run(request: ChunkRequest, implementation: str | None = None, lean: bool | None = None
        ) -> ArmResult:
    """Run a chunk of R = len(run_ids) independent DQN agents for ``request.minutes``.

    On WaterWorld's CPU (vector and nres) the chunk runs in the compiled twin
    (:func:`~neorl_torch.baselines.dqn_lean.run_lean`), the same algorithm without the torchrl
    plumbing, several times faster; ``implementation="reference"`` (:mod:`neorl_torch.compiled`;
    ``lean`` is its deprecated alias), the water maze, another device and the options the twin
    lacks (:data:`~neorl_torch.baselines.dqn_lean.LEAN_MISSING`) run the reference
    (:func:`~neorl_torch.baselines.dqn_reference.run_reference`).
    """
    validate_dqn(request.params, request.arm, request.task)
    args = args_from_request(Args, request)
    torch.set_num_threads(request.threads)
    if runs_compiled_loop(request, implementation, lean, "dqn") and lean_supported(request, args):
        from threadpoolctl import threadpool_limits

        # scipy's BLAS (the compiled gradient step's products) on the chunk's threads, as torch
        with threadpool_limits(limits=request.threads, user_api="blas"):
            return run_lean(request, args)
    return run_reference(request, args)


def main(argv: list[str] | None = None) -> ArmResult:
    """``python -m neorl_torch.baselines.dqn --runs 4 --minutes 2 --observation nres``."""
    args = parse_args(Args, argv, description=__doc__.splitlines()[0])
    return run_script("dqn", args, run, validate_dqn)


if __name__ == "__main__":
    main()
