"""Plumbing the baselines share: parameter checks, seeds, reward bins, progress, logs, the CLI.

Nothing here is part of any algorithm. :class:`Recorder` does for a baseline what
:class:`~neorl_torch.training.NeoRLTrainer` does around the neoRL agent: it bins the true game
reward of every step in 0.2 s bins (:class:`~neorl_torch.metrics.RewardBinner`), counts catches per
collector batch, reports progress about every 0.05 game minutes, writes the trainer's TensorBoard
tags against game steps and builds the :class:`~neorl_torch.arms.ArmResult`.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import math
import textwrap
import time
import typing
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from neorl_torch import keys
from neorl_torch.arms import ArmResult, ChunkRequest, late_escape_latency, record_escapes
from neorl_torch.envs.engine import KIND_GREEN, KIND_RED
from neorl_torch.envs.watermaze import REACHED, TRIAL_STEPS
from neorl_torch.metrics import (
    BIN_SECONDS,
    RewardBinner,
    final_proficiency,
    reward_rate,
    steps_per_bin_for,
)

#: Game minutes between two ``request.progress`` calls.
PROGRESS_EVERY_MINUTES = 0.05
#: Game seconds per collector batch and between two TensorBoard points (the trainer's defaults).
BATCH_SECONDS = 0.2


# ---------------------------------------------------------------------------- parameter checks
def algorithm_fields(args_cls: type) -> list[str]:
    """Names of the ``Args`` fields that are an arm's ``params`` (after the common ones)."""
    return [f.name for f in dataclasses.fields(args_cls) if f.metadata.get("param", True)]


def common(default: Any) -> Any:
    """An ``Args`` field that belongs to the run (runs, minutes, seed ...), not to ``params``."""
    return dataclasses.field(default=default, metadata={"param": False})


def check_keys(params: dict[str, Any], allowed: list[str], where: str) -> None:
    """Raise ConfigError for a key of ``params`` that is not in ``allowed``."""
    from neorl_torch.config import ConfigError

    if not isinstance(params, dict):
        raise ConfigError(f"{where} must be a mapping, got {type(params).__name__}")
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ConfigError(f"unknown key {where}.{unknown[0]}; allowed: {sorted(allowed)}")


def check_number(
    params: dict[str, Any],
    key: str,
    where: str,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
    optional: bool = False,
) -> None:
    """Raise ConfigError unless ``params[key]`` (if present) is a number in the given range.

    The message names the key, what is allowed and the value, e.g.
    ``"arm DQN.params.lr must be a number > 0, got -1"``.
    """
    from neorl_torch.config import ConfigError

    if key not in params or (optional and params[key] is None):
        return
    value = params[key]
    what = "an integer" if integer else "a number"
    if low > -math.inf and high < math.inf:
        what += f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low > -math.inf:
        what += f" {'>' if low_open else '>='} {low:g}"
    elif high < math.inf:
        what += f" {'<' if high_open else '<='} {high:g}"
    if optional:
        what += " or null"
    types = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    ok_type = isinstance(value, types)
    ok = (
        ok_type
        and not isinstance(value, bool)
        and math.isfinite(value)
        and (value > low if low_open else value >= low)
        and (value < high if high_open else value <= high)
    )
    if not ok:
        raise ConfigError(f"{where}.{key} must be {what}, got {value!r}")


def check_choice(params: dict[str, Any], key: str, where: str, choices: tuple[str, ...]) -> None:
    """Raise ConfigError unless ``params[key]`` (if present) is one of ``choices``."""
    from neorl_torch.config import ConfigError

    if key in params and params[key] not in choices:
        raise ConfigError(f"{where}.{key} must be one of {list(choices)}, got {params[key]!r}")


def check_bool(params: dict[str, Any], key: str, where: str) -> None:
    """Raise ConfigError unless ``params[key]`` (if present) is true or false."""
    from neorl_torch.config import ConfigError

    if key in params and not isinstance(params[key], bool):
        raise ConfigError(f"{where}.{key} must be true or false, got {params[key]!r}")


def args_from_request(args_cls: type, request: ChunkRequest) -> Any:
    """The ``Args`` of a chunk: the defaults, overridden by the request and its params."""
    return args_cls(
        **request.params,
        runs=len(request.run_ids),
        minutes=request.minutes,
        seed=request.seed,
        threads=request.threads,
    )


# ---------------------------------------------------------------------------- seeds
def torch_seed(seed: int, purpose: str) -> int:
    """A seed for ``torch.manual_seed`` from the arm's seed and a purpose.

    It does not depend on the run ids, so draws shared by all runs of a chunk (such as replay
    sample indices) are the same in every chunk of the arm.
    """
    tag = int.from_bytes(purpose.encode()[:8].ljust(8, b"\0"), "little") & 0x7FFFFFFF
    return int(np.random.SeedSequence(seed, spawn_key=(tag,)).generate_state(1, np.uint64)[0] >> 1)


def run_generators(seed: int, run_ids: list[int], purpose: str) -> list[torch.Generator]:
    """One ``torch.Generator`` per run, seeded from (seed, run id, purpose)."""
    from neorl_torch.random import run_keys

    return [torch.Generator().manual_seed(int(k)) for k in run_keys(seed, run_ids, purpose)]


# ---------------------------------------------------------------------------- outcome, bins, logs
def batch_outcome(next_td: TensorDictBase) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True game reward, green and red catches per step of a ``("next", ...)`` batch [R, T].

    The water maze has no creeps: its "green" are the platform reaches, its "red" are 0.
    """
    reward = next_td.get(keys.REWARD).reshape(next_td.shape).numpy().astype(np.float64)
    if REACHED in next_td.keys():
        green = next_td.get(REACHED).numpy().astype(np.int64)
        return reward, green, np.zeros_like(green)
    caught = next_td.get(keys.CAUGHT)
    kind = next_td.get(keys.CONTACT_KIND)
    green = (caught & (kind == KIND_GREEN)).sum(-1).numpy()
    red = (caught & (kind == KIND_RED)).sum(-1).numpy()
    return reward, green, red


def total_steps(request: ChunkRequest, steps_per_batch: int) -> int:
    """Game steps of the chunk, rounded up to whole batches (as the neoRL trainer does)."""
    steps = request.minutes * 60 * request.world.steps_per_second
    return max(1, math.ceil(steps / steps_per_batch - 1e-9)) * steps_per_batch


class Recorder:
    """Bins, catch counts, progress and TensorBoard scalars of one chunk, batch by batch.

    On the water maze (``request.task == "watermaze"``) it also keeps (game second, escape
    latency) of every platform reach and reports, as the neoRL arm does,
    ``metrics["escape_latency_s"]``: per run, the mean escape latency (s) of the trials that end
    in the last 10 % of game time (NaN if none).

    Args:
        request (ChunkRequest): the chunk (its progress callback, tb_dir, world).
        hyperparameters (dict): written once to TensorBoard as a table.
    """

    def __init__(self, request: ChunkRequest, hyperparameters: dict[str, Any]) -> None:
        self.request = request
        self.num_runs = len(request.run_ids)
        self.world = request.world
        self.binner = RewardBinner(self.num_runs, steps_per_bin_for(BIN_SECONDS, self.world.dt))
        self.step = 0
        self._green: list[np.ndarray] = []
        self._red: list[np.ndarray] = []
        self.maze = request.task == "watermaze"
        self.escapes: list[list[tuple[float, float]]] = [[] for _ in range(self.num_runs)]
        self._last_progress = 0.0
        self.logger = None
        if request.tb_dir is not None:
            from neorl_torch.tb import TBLogger

            self.logger = TBLogger(request.tb_dir)
            self.logger.hyperparameters(
                {"arm": request.arm, "kind": request.kind, "run_ids": str(request.run_ids),
                 "seed": request.seed, "minutes": request.minutes, **hyperparameters}
            )
        self._t_start = self._t_log = time.perf_counter()
        self._steps_at_log = 0

    def start(self) -> None:
        """Start the wall clock (call right before the loop)."""
        self._t_start = self._t_log = time.perf_counter()

    def record(
        self,
        next_td: TensorDictBase,
        losses: dict[str, float] | None = None,
        learner_reward: torch.Tensor | None = None,
    ) -> None:
        """Take one batch.

        Args:
            next_td: the batch's ``("next", ...)`` TensorDict [R, T] (true game reward, catches).
            losses: loss figures of the batch, logged under ``losses/`` unless they carry a
                namespace of their own (``charts/epsilon``).
            learner_reward (Tensor, [R, T] or [R, T, 1], optional): the reward the learner saw,
                logged as ``charts/learner_reward_per_s``; the bins always hold the game's.
        """
        reward, green, red = batch_outcome(next_td)
        T = reward.shape[1]
        if self.maze:  # green are the platform reaches
            record_escapes(self.escapes, green, next_td.get(TRIAL_STEPS).numpy(), self.step,
                           self.world.dt)
        self.binner.update(reward)
        self._green.append(green.sum(axis=1, keepdims=True))
        self._red.append(red.sum(axis=1, keepdims=True))
        self.step += T
        minutes = self.step / 60 / self.world.steps_per_second
        if self.request.progress is not None and (
            minutes - self._last_progress >= PROGRESS_EVERY_MINUTES - 1e-9
        ):
            self.request.progress(minutes)
            self._last_progress = minutes
        if self.logger is not None:
            now = time.perf_counter()
            seconds = T * self.world.dt
            wall = now - self._t_log
            metrics = {
                "charts/proficiency": reward.sum(axis=1).mean() / seconds,
                "charts/green_per_s": green.sum(axis=1).mean() / seconds,
                "charts/red_per_s": red.sum(axis=1).mean() / seconds,
                "time/agent_steps_per_s": (
                    self.num_runs * (self.step - self._steps_at_log) / wall
                    if wall > 0
                    else math.nan
                ),
            }
            if learner_reward is not None:
                metrics["charts/learner_reward_per_s"] = (
                    learner_reward.reshape(reward.shape).sum(-1).mean().item() / seconds
                )
            # Loss figures go under losses/ unless they carry their own namespace.
            metrics.update({k if "/" in k else f"losses/{k}": v for k, v in (losses or {}).items()})
            self.logger.scalars(metrics, self.step)
            self._t_log, self._steps_at_log = now, self.step

    def result(self) -> ArmResult:
        """The chunk's result; closes the TensorBoard writer."""
        wall = time.perf_counter() - self._t_start
        if self.logger is not None:
            self.logger.close()
            self.logger = None
        if self.request.progress is not None and self._last_progress < self.request.minutes:
            self.request.progress(self.request.minutes)
            self._last_progress = self.request.minutes
        metrics = {}
        if self.maze:
            metrics["escape_latency_s"] = late_escape_latency(
                {"escapes": self.escapes}, self.num_runs, self.request.minutes * 60
            )
        return ArmResult(
            rewards=np.array(self.binner.bins),
            agent_steps_per_second=self.num_runs * self.step / wall if wall > 0 else math.nan,
            wall_seconds=wall,
            green=np.concatenate(self._green, axis=1),
            red=np.concatenate(self._red, axis=1),
            metrics=metrics,
        )


# ---------------------------------------------------------------------------- CLI
def _field_docs(args_cls: type) -> dict[str, str]:
    """The one-line string under each ``Args`` field (as tyro reads them for ``--help``)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(args_cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, after in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _parser_for(hint: Any) -> Any:
    """An argparse ``type`` for a field's type hint (``X | None`` accepts ``none``)."""
    options = [h for h in typing.get_args(hint) if h is not type(None)] or [hint]
    base = options[0]

    def parse(text: str) -> Any:
        if text.lower() in ("none", "null") and type(None) in typing.get_args(hint):
            return None
        return base(text)

    return parse


def parse_args(args_cls: type, argv: list[str] | None = None, description: str = "") -> Any:
    """Parse ``--field value`` options for every field of an ``Args`` dataclass."""
    parser = argparse.ArgumentParser(
        description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    hints = typing.get_type_hints(args_cls)
    docs = _field_docs(args_cls)
    for f in dataclasses.fields(args_cls):
        flag = "--" + f.name.replace("_", "-")
        if hints[f.name] is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                                help=docs.get(f.name, ""))
        else:
            parser.add_argument(flag, type=_parser_for(hints[f.name]), default=f.default,
                                help=docs.get(f.name, ""), metavar=f.name.upper())
    return args_cls(**vars(parser.parse_args(argv)))


def run_script(kind: str, args: Any, params: dict[str, Any] | None = None) -> ArmResult:
    """Run ``args.runs`` runs of an arm kind as one chunk and print their proficiency.

    The chunk goes through the arm interface (``validate_params``, ``run_chunk``); ``params``
    defaults to the algorithm fields of ``args``. ``args.task`` (if the ``Args`` have it) picks
    the task: WaterWorld or the water maze, each with its default config.
    """
    from pathlib import Path

    from neorl_torch.arms import run_chunk, validate_params

    if params is None:
        params = {name: getattr(args, name) for name in algorithm_fields(type(args))}
    task = getattr(args, "task", "waterworld")
    validate_params(kind, params, f"arm {kind}.params", task)
    if task == "watermaze":
        from neorl_torch.envs.watermaze import WaterMazeConfig

        world: Any = WaterMazeConfig()
    else:
        from neorl_torch.envs.config import WaterWorldConfig

        world = WaterWorldConfig()
    request = ChunkRequest(
        arm=kind,
        kind=kind,
        params=params,
        run_ids=list(range(args.runs)),
        seed=args.seed,
        minutes=args.minutes,
        tb_dir=Path(args.tb_dir) if args.tb_dir else None,
        threads=args.threads,
        world=world,
        task=task,
    )
    result = run_chunk(request)
    rate = reward_rate(result.rewards)  # [R, nbins] R/s
    final = final_proficiency(rate)
    bins_per_minute = round(60 / BIN_SECONDS)
    starts = range(0, rate.shape[1], bins_per_minute)
    minutes = [rate[:, i : i + bins_per_minute].mean() for i in starts]
    print(f"{kind}: {args.runs} runs x {args.minutes:g} game min, "
          f"{result.wall_seconds:.1f} s wall, {result.agent_steps_per_second:,.0f} agent-steps/s")
    print("R/s per game minute:", " ".join(f"{m:.2f}" for m in minutes))
    print(f"final proficiency (last 10%): {final.mean:.3f} +- {final.half_width:.3f} R/s; "
          f"per run {np.round(final.per_run, 2).tolist()}")
    for name, values in result.metrics.items():
        finite = values[np.isfinite(values)]
        mean = finite.mean() if finite.size else math.nan
        print(f"{name}: mean {mean:.2f} over {finite.size} runs with a value; per run "
              f"{np.round(values, 1).tolist()}")
    return result
