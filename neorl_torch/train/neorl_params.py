"""The ``params`` of a neoRL arm: :class:`NeoRLArmParams`, checked strictly for a task.

A study's neoRL arm (:mod:`neorl_torch.studies.neorl_arm`) and a saved neoRL agent's config
(:mod:`neorl_torch.train.neorl_saved`, read back by ``neorl-torch eval`` and ``watch``) pass the
same check, so a file edited by hand is refused as a config file would be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from neorl_torch.agent.config import AgentConfig
from neorl_torch.config import (
    ConfigError,
    from_dict,
    require_choice,
    require_integer,
    require_range,
)
from neorl_torch.train.chunks import TASKS, check_task
from neorl_torch.train.clock import BATCH_SECONDS

#: The encoder a latent arm reads unless it names a file: the package's own
#: (neorl_torch/envs/shipped_encoder.py).
DEFAULT_ENCODER = "shipped"


@dataclass
class NeoRLArmParams:
    """The ``params`` of a neoRL arm, each default written here once.

    On WaterWorld the agent navigates by ``agent.modalities``; the maze-only fields (below
    ``desire_after_minutes``) are refused there rather than ignored. On the water maze
    (``task: watermaze``) its navigation space is ``modality`` instead, its desire the
    anticipated reward it learns per tile (weighted by ``agent.desire[0]``; ``agent.anticipation``
    says how), and ``agent.modalities`` is refused.
    """

    agent: AgentConfig = field(default_factory=AgentConfig)
    """the neoRL agent (AgentConfig fields)"""
    batch_seconds: float = BATCH_SECONDS
    """game seconds per collector batch; the OVFs learn from each batch as it arrives"""
    desire_after_minutes: float | None = None
    """latent learning: desire nothing (act at random, keep learning) until this game minute;
    null: desire from the start"""
    desire_schedule: list[dict[str, Any]] | None = None
    """desire switches during a run: a list of {minute: m, desire: [green, red]}, minutes
    increasing; from game minute m on, the agent desires that (before the first, agent.desire);
    each switch is logged as the scalars desire/green and desire/red (docs/desire-switch.md);
    null: agent.desire throughout"""
    modality: str = "pc"
    """water maze only: the navigation space, "pc" (place cells of the true position) or
    "latent" (the latent space of the maze's pixel autoencoder)"""
    encoder: str = DEFAULT_ENCODER
    """water maze only, latent: "shipped" (the encoder shipped in the package, for the default
    maze's frames) or the path of an encoder file (trained there first if it is missing)"""
    pairs: list[list[int]] = field(default_factory=lambda: [[0, 1]])
    """water maze only, latent: pairs [i, j] of latent dimensions, each tiled as one map"""
    calibration_steps: int = 2000
    """water maze only, latent: steps of random exploration (in 8 mazes) that calibrate the
    latent tiles' bounds"""

    @classmethod
    def from_params(cls, params: dict[str, Any], where: str, task: str = "waterworld"
                    ) -> NeoRLArmParams:
        """The typed params of an arm's ``params`` mapping, checked strictly for ``task``.

        Raises:
            ConfigError: naming the bad key (with ``where``), its value and what is allowed.
        """
        if isinstance(params, dict) and "anticipation" in params:
            raise ConfigError(
                f"{where}.anticipation is read from {where}.agent.anticipation (an AgentConfig "
                f"field), got it in {where}"
            )
        arm = from_dict(cls, params, where)
        arm.agent.validate(f"{where}.agent")
        check_task(task, TASKS, "kind 'neorl'", where)
        if task == "waterworld":
            maze_keys = [key for key in MAZE_ONLY_KEYS if key in params]
            if maze_keys:
                raise ConfigError(
                    f"{where}.{maze_keys[0]} is read on task 'watermaze' only (the water maze's "
                    f"navigation space), got it on task='waterworld'; WaterWorld arms choose "
                    f"modalities with {where}.agent.modalities"
                )
        elif "modalities" in (params.get("agent") or {}):
            raise ConfigError(
                f"{where}.agent.modalities is not read on task 'watermaze'; the maze's navigation "
                f"space is {where}.modality ('pc' or 'latent')"
            )
        elif arm.agent.aversion_radius is not None or arm.agent.aversion_balance:
            raise ConfigError(
                f"{where}.agent.aversion_radius and aversion_balance are read on task "
                f"'waterworld' only (the water maze has no aversive elements), got one on "
                f"task='watermaze'"
            )
        require_choice(f"{where}.modality", arm.modality, ("pc", "latent"))
        if not all(len(p) == 2 and all(d >= 0 for d in p) for p in arm.pairs):
            raise ConfigError(
                f"{where}.pairs must be a list of [i, j] latent dimensions, got {arm.pairs!r}"
            )
        require_integer(f"{where}.calibration_steps", arm.calibration_steps, 1)
        require_range(f"{where}.batch_seconds", arm.batch_seconds, 0, math.inf, low_open=True)
        if arm.desire_after_minutes is not None:
            require_range(f"{where}.desire_after_minutes", arm.desire_after_minutes, 0, math.inf)
        if arm.desire_schedule is not None:
            if arm.desire_after_minutes is not None:
                raise ConfigError(
                    f"{where}.desire_schedule and {where}.desire_after_minutes both set the "
                    f"desire over time; give one (a schedule starting with {{minute: 0, desire: "
                    f"[0, 0]}} is the latent-learning phase)"
                )
            arm.desire_schedule = check_desire_schedule(arm.desire_schedule,
                                                        f"{where}.desire_schedule")
        return arm


def check_desire_schedule(schedule: Any, where: str) -> list[dict[str, Any]]:
    """A desire schedule, checked: ``[{minute, desire: [green, red]}, ...]``, minutes increasing.

    Raises:
        ConfigError: naming the entry, its value and what is allowed.
    """
    if not isinstance(schedule, list) or not schedule:
        raise ConfigError(f"{where} must be a non-empty list of {{minute, desire}}, got "
                          f"{schedule!r}")
    checked, last = [], -math.inf
    for i, entry in enumerate(schedule):
        name = f"{where}[{i}]"
        if not isinstance(entry, dict) or set(entry) != {"minute", "desire"}:
            raise ConfigError(f"{name} must be {{minute: m, desire: [green, red]}}, got {entry!r}")
        minute, desire = entry["minute"], entry["desire"]
        require_range(f"{name}.minute", minute, 0, math.inf)
        if not minute > last:
            raise ConfigError(f"{name}.minute must be after the previous entry's ({last:g}), got "
                              f"{minute!r}")
        if not (isinstance(desire, list) and len(desire) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in desire)):
            raise ConfigError(f"{name}.desire must be [green, red], two finite numbers, got "
                              f"{desire!r}")
        checked.append({"minute": float(minute), "desire": [float(v) for v in desire]})
        last = float(minute)
    return checked


def desire_at(schedule: list[dict[str, Any]] | None, default: list[float], minute: float
              ) -> list[float]:
    """The desire a schedule gives at game ``minute`` (``default`` before its first entry)."""
    desire = list(default)
    for entry in schedule or []:
        if minute + 1e-9 >= entry["minute"]:
            desire = list(entry["desire"])
    return desire


#: Value maps a study logs per neoRL run (of its first few runs: trainer.VALUE_MAP_RUNS).
VALUE_MAPS_PER_RUN = 5

#: neoRL arm fields that only the water maze reads (its PC or latent navigation space).
MAZE_ONLY_KEYS = ("modality", "encoder", "pairs", "calibration_steps")


def validate_neorl(params: dict[str, Any], where: str, task: str = "waterworld"
                   ) -> NeoRLArmParams:
    """Check a neoRL arm's parameters for its task (:meth:`NeoRLArmParams.from_params`)."""
    return NeoRLArmParams.from_params(params, where, task)
