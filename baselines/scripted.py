# Scripted baselines on the batched WaterWorld: uniform random actions and chase-the-nearest-green.
"""Scripted controllers: the floor (uniform random) and a ceiling (chase) of WaterWorld.

Neither learns. Both act on all R worlds of a chunk at once with tensor ops and step the batched
env directly, 0.2 s of game time (10 steps) per batch. On the CPU a chunk runs in a lean loop on
the engine instead (compiled kernels of the same float32 arithmetic, the same bits;
``implementation="reference"`` runs the env loop). ``random`` also runs on the water maze
(``task: watermaze``; it reports the platform reaches as "green" and the escape latency metric);
``chase`` reads the creeps on WaterWorld; on the water maze it steers at the platform (the maze
reports the platform's position for analysis; no learner reads it), the maze's ceiling.

- ``random`` (arm kind ``random``): each step, each run draws its action uniformly from the four,
  from a counter-based stream keyed by (seed, run id), so run r acts the same in any chunk.
- ``chase`` (arm kind ``chase``): steer toward the nearest green creep. The target is the creep's
  position ``lead`` times (distance / speed) seconds ahead along its velocity; the desired velocity
  points at the target with magnitude ``min(speed, gain * distance)``; red creeps closer than
  ``avoid_radius`` push the desired velocity away from them (weight ``avoid``, growing linearly as
  the red creep gets closer). The chosen action is the one whose velocity increment brings the
  agent's velocity closest to the desired one: ``argmin_a |v + acc * e_a - v_desired|``.
  On the water maze the target is the platform, which stands still (no lead, nothing to avoid).

Their figures with the defaults (on WaterWorld and the water maze), their speed and the chase
controller's tuning are in docs/baselines.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from neorl_torch import keys
from neorl_torch.agent.random import run_keys, uniform
from neorl_torch.baselines import _lean_arm_kernels as kernels
from neorl_torch.baselines.common import (
    CommonArgs,
    algorithm_fields,
    args_from_request,
    check_keys,
    common,
    param,
    params_from_dict,
    parse_args,
    run_script,
    runs_compiled_loop,
)
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.engine import ACTION_DIRECTIONS, KIND_GREEN, KIND_RED
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.envs.watermaze import REACHED, TRIAL_STEPS, WaterMazeTorchEnv
from neorl_torch.train.chunks import TASKS, ArmResult, ChunkRequest, check_task
from neorl_torch.train.clock import BATCH_SECONDS, steps_per_batch, total_steps
from neorl_torch.train.recorder import Recorder


@dataclass
class Args(CommonArgs):
    """Parameters of the scripted controllers (the chase fields are the ``chase`` arm's params)."""

    # Common arguments: CommonArgs' (runs, minutes, seed, threads, tb_dir, task), with
    minutes: float = common(3.0)
    """game minutes per run"""
    policy: str = common("chase")
    """which controller: random or chase (script only)"""

    # Chase arguments
    speed: float = param(600.0, low=0, low_open=True)
    """desired speed toward the target (px/s)"""
    gain: float = param(8.0, low=0, low_open=True)
    """desired speed per px of distance near the target (1/s): speed = min(speed, gain * dist)"""
    lead: float = param(1.0, low=0)
    """aim at the creep's position lead * (dist / speed) seconds ahead (0: at the creep)"""
    avoid: float = param(0.5, low=0)
    """weight of the push away from a red creep, relative to speed (0: ignore red creeps)"""
    avoid_radius: float = param(50.0, low=0, low_open=True)
    """red creeps closer than this push the agent away (px, between centres)"""


CHASE_PARAMS = algorithm_fields(Args)


def validate_random(params: dict[str, Any], where: str, task: str = "waterworld") -> None:
    """The random arm takes no parameters and runs on either task."""
    check_keys(params, [], where)
    check_task(task, TASKS, "kind 'random'", where)


def validate_chase(params: dict[str, Any], where: str, task: str = "waterworld") -> Args:
    """Check a chase arm's parameters (the chase fields of :class:`Args`) and its task.

    Returns:
        Args: the typed parameters (the common fields at their defaults).
    """
    check_task(task, TASKS, "kind 'chase'", where)
    return params_from_dict(Args, params, where)


def make_env(request: ChunkRequest) -> WaterWorldTorchEnv | WaterMazeTorchEnv:
    """R = len(run_ids) fresh worlds (or water mazes); world r draws from (seed, run_ids[r])."""
    env_cls = WaterMazeTorchEnv if request.task == "watermaze" else WaterWorldTorchEnv
    return env_cls(
        len(request.run_ids), request.world, seed=request.seed, world_ids=request.run_ids
    )


# ---------------------------------------------------------------------------- POLICIES
class RandomPolicy:
    """Uniform random actions, one counter-based stream per run."""

    def __init__(self, seed: int, run_ids: list[int]) -> None:
        self.keys = run_keys(seed, run_ids, "random")
        self.steps = 0

    def __call__(self, td: TensorDictBase) -> torch.Tensor:
        """Actions [R] for states [R]."""
        u = uniform(self.keys, self.steps, 1)[:, 0]  # [R] in [0, 1)
        self.steps += 1
        return (u * len(ACTION_DIRECTIONS)).long().clamp_(max=len(ACTION_DIRECTIONS) - 1)

    def act_on_engine(self, engine: Any, out: Any, platform: Any = None) -> None:
        """The same actions into int64 array ``out`` [R], in one compiled call (lean loop)."""
        kernels.random_actions(self.keys.numpy(), self.steps, len(ACTION_DIRECTIONS), out)
        self.steps += 1


class ChasePolicy:
    """Steer toward the nearest green creep, or the water maze's platform (module docstring)."""

    def __init__(self, args: Args, world: WaterWorldConfig) -> None:
        self.args = args
        self.accel = world.agent_acceleration
        self.directions = torch.as_tensor(ACTION_DIRECTIONS, dtype=torch.float32)  # [A, 2]

    def act_on_engine(self, engine: Any, out: Any, platform: Any = None) -> None:
        """The same actions into int64 array ``out`` [R], in one compiled call (lean loop).

        ``platform`` (float32 [2]): the water maze's platform, the target (None: WaterWorld).
        Python floats meet the float32 state as torch rounds them: once, to float32.
        """
        a, f32 = self.args, np.float32
        if platform is not None:
            kernels.chase_platform_actions(
                engine._bodies, engine._origin, platform, self.directions.numpy(),
                f32(self.accel), f32(a.speed), f32(a.gain), out,
            )
            return
        kernels.chase_actions(
            engine._bodies, engine._origin, engine._creep_kind, KIND_GREEN, KIND_RED,
            self.directions.numpy(), f32(self.accel), f32(a.speed), f32(a.gain), f32(a.lead),
            a.avoid > 0, f32(a.avoid * a.speed), f32(a.avoid_radius), out,
        )

    def __call__(self, td: TensorDictBase) -> torch.Tensor:
        """Actions [R] for states [R]."""
        a = self.args
        p = td.get(keys.AGENT_POSITION)  # [R, 2] px
        v = td.get(keys.AGENT_VELOCITY)  # [R, 2] px/s
        if keys.PLATFORM_POSITION in td.keys():
            # The water maze: the platform stands still, nothing to avoid.
            aim = td.get(keys.PLATFORM_POSITION) - p
            aim_dist = aim.norm(dim=-1, keepdim=True).clamp_min(1e-6)
            desired = aim / aim_dist * torch.clamp(a.gain * aim_dist, max=a.speed)
            candidates = v.unsqueeze(1) + self.accel * self.directions  # [R, A, 2]
            return (candidates - desired.unsqueeze(1)).norm(dim=-1).argmin(dim=1)
        creeps = td.get(keys.CREEP_POSITION)  # [R, C, 2] px
        creep_v = td.get(keys.CREEP_VELOCITY)  # [R, C, 2] px/s
        kind = td.get(keys.CREEP_KIND)  # [R, C]
        offset = creeps - p.unsqueeze(1)  # [R, C, 2] agent -> creep
        dist = offset.norm(dim=-1)  # [R, C]
        # The nearest green creep (the board resets when none is left, so one always exists).
        nearest = torch.where(kind == KIND_GREEN, dist, math.inf).argmin(dim=1)  # [R]
        pick = nearest.view(-1, 1, 1).expand(-1, 1, 2)
        target_offset = offset.gather(1, pick).squeeze(1)  # [R, 2]
        target_v = creep_v.gather(1, pick).squeeze(1)
        target_dist = target_offset.norm(dim=-1, keepdim=True)
        # Lead the target by the time the agent needs to get there at the desired speed.
        aim = target_offset + a.lead * target_v * target_dist / a.speed
        aim_dist = aim.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        desired = aim / aim_dist * torch.clamp(a.gain * aim_dist, max=a.speed)  # [R, 2] px/s
        if a.avoid > 0:
            # Red creeps within avoid_radius push away, linearly stronger as they get closer.
            closeness = ((a.avoid_radius - dist) / a.avoid_radius).clamp_min(0)  # [R, C]
            closeness = torch.where(kind == KIND_RED, closeness, 0.0)
            away = -offset / dist.clamp_min(1e-6).unsqueeze(-1)  # [R, C, 2] unit, creep -> agent
            desired = desired + a.avoid * a.speed * (closeness.unsqueeze(-1) * away).sum(1)
        # The action whose velocity increment lands closest to the desired velocity.
        candidates = v.unsqueeze(1) + self.accel * self.directions  # [R, A, 2]
        return (candidates - desired.unsqueeze(1)).norm(dim=-1).argmin(dim=1)


# ---------------------------------------------------------------------------- LOOP
def _run(request: ChunkRequest, policy: Any, hyperparameters: dict[str, Any]) -> ArmResult:
    env = make_env(request)
    batch_steps = steps_per_batch(BATCH_SECONDS, request.world.steps_per_second)
    steps = total_steps(request.minutes, request.world.steps_per_second, batch_steps)
    recorder = Recorder.for_chunk(request, hyperparameters)
    outcome = [keys.REWARD, REACHED, TRIAL_STEPS, keys.BOARD_RESET] if request.task == "watermaze" \
        else [keys.REWARD, keys.CAUGHT, keys.CONTACT_KIND]
    # TRY NOT TO MODIFY: step all worlds, one batch of 0.2 s game time at a time
    with torch.no_grad():
        td = env.reset()
        recorder.start()
        for _ in range(steps // batch_steps):
            nexts = []
            for _ in range(batch_steps):
                td.set(keys.ACTION, policy(td))
                nxt = env.step(td).get(keys.NEXT)
                nexts.append(nxt.select(*outcome))
                td = nxt
            recorder.record(torch.stack(nexts, dim=1))
    return recorder.result()


def _run_lean(request: ChunkRequest, policy: Any, hyperparameters: dict[str, Any]) -> ArmResult:
    """:func:`_run` straight on the engine (or the water maze): the same numbers, to the bit.

    Per step one compiled call chooses every run's action from the engine's bodies
    (``policy.act_on_engine``), the engine (or the maze) steps and one call notes the reward,
    catches (or reaches) and, on the maze, the trial clock; no TensorDicts, and no pixels
    rendered on the maze (no scripted policy reads them). The same reset, draws and float32
    arithmetic as the env loop (``tests/baselines/test_lean_arms.py`` runs both).
    """
    env = make_env(request)
    maze = env.maze if request.task == "watermaze" else None
    engine = maze.engine if maze is not None else env.engine
    platform = None if maze is None else maze.platform_position.astype(np.float32)
    R = len(request.run_ids)
    T = steps_per_batch(BATCH_SECONDS, request.world.steps_per_second)
    steps = total_steps(request.minutes, request.world.steps_per_second, T)
    recorder = Recorder.for_chunk(request, hyperparameters)
    actions = np.zeros(R, dtype=np.int64)
    rewards = np.zeros((R, T))
    rewards32 = np.zeros((R, T), dtype=np.float32)
    green = np.zeros((R, T), dtype=np.int64)
    red = np.zeros((R, T), dtype=np.int64)
    trial_steps = np.zeros((R, T), dtype=np.int64)
    ended = np.zeros((R, T), dtype=bool)
    if maze is not None:
        maze.reset()  # env.reset()
    else:
        engine.reset()
    recorder.start()
    for _ in range(steps // T):
        for t in range(T):
            policy.act_on_engine(engine, actions, platform)
            if maze is None:
                events = engine._step_compiled(actions)
                kernels.outcome(events.reward, events.caught, events.contact_kind, KIND_GREEN, t,
                                rewards, rewards32, green, red)
            else:
                events = maze.step(actions)
                kernels.maze_outcome(events.reward, events.reached, events.trial_steps,
                                     events.board_reset, t, rewards, rewards32, green,
                                     trial_steps, ended)
        if maze is None:
            recorder.record_outcome(rewards, green, red)
        else:  # platform reaches count as green, nothing as red (batch_outcome)
            recorder.record_outcome(rewards, green, red, trial_steps, ended=ended)
    return recorder.result()


def run_random(
    request: ChunkRequest, implementation: str | None = None, lean: bool | None = None
) -> ArmResult:
    """Run a chunk of the uniform random controller (WaterWorld or the water maze).

    On the CPU the chunk runs in :func:`_run_lean`, its compiled twin, on both tasks
    (``implementation="reference"``: the env loop; ``lean`` is its deprecated alias).
    """
    validate_random(request.params, request.arm, request.task)
    policy = RandomPolicy(request.seed, request.run_ids)
    if runs_compiled_loop(request, implementation, lean, "random"):
        return _run_lean(request, policy, {})
    return _run(request, policy, {})


def run_chase(
    request: ChunkRequest, implementation: str | None = None, lean: bool | None = None
) -> ArmResult:
    """Run a chunk of the chase controller (nearest green creep; the maze's platform).

    On the CPU the chunk runs in :func:`_run_lean`, its compiled twin, on both tasks
    (``implementation="reference"``: the env loop; ``lean`` is its deprecated alias).
    """
    validate_chase(request.params, request.arm, request.task)
    args = args_from_request(Args, request)
    params = {name: getattr(args, name) for name in CHASE_PARAMS}
    policy = ChasePolicy(args, request.world)
    if runs_compiled_loop(request, implementation, lean, "chase"):
        return _run_lean(request, policy, params)
    return _run(request, policy, params)


def main(argv: list[str] | None = None) -> ArmResult:
    """``python -m neorl_torch.baselines.scripted --policy chase --runs 8 --minutes 3``."""
    import sys

    args = parse_args(Args, argv, description=__doc__.splitlines()[0])
    if args.policy not in ("random", "chase"):
        sys.exit(f"--policy must be random or chase, got {args.policy!r}")
    params = {} if args.policy == "random" else {name: getattr(args, name) for name in CHASE_PARAMS}
    if args.policy == "random":
        return run_script("random", args, run_random, validate_random, params)
    return run_script("chase", args, run_chase, validate_chase, params)

if __name__ == "__main__":
    main()
