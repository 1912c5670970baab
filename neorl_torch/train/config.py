"""Typed configuration of a neoRL training run, read from YAML with strict checking.

Every section is a dataclass whose fields carry their unit in a docstring. Unknown keys and bad
values raise :class:`~neorl_torch.config.ConfigError`, naming the key (with its section), the value
and what is allowed. ``configs/*.yaml`` use the same field names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from neorl_torch.agent.config import AgentConfig
from neorl_torch.compiled import IMPLEMENTATIONS
from neorl_torch.config import (
    MAX_MINUTES,
    MAX_RUNS,
    ConfigError,
    from_dict,
    read_yaml,
    require_choice,
    require_integer,
    require_range,
)
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.tasks import world_config
from neorl_torch.train.clock import BATCH_SECONDS, steps_per_batch, total_steps


@dataclass
class TrainConfig:
    """One training setup: R independent neoRL runs on WaterWorld for a budget of game time."""

    name: str = "neorl"
    """name of the setup (log folders are named after it)"""
    runs: int = 4
    """R, independent agents, each in its own world"""
    minutes: float = 15.0
    """game minutes per run"""
    seed: int = 0
    """seed; run r's world and agent draw from (seed, r)"""
    batch_seconds: float = BATCH_SECONDS
    """game seconds per collector batch; the OVFs learn from each batch as it arrives"""
    env: dict[str, Any] = field(default_factory=dict)
    """WaterWorld parameters (WaterWorldConfig fields); empty for the defaults"""
    agent: AgentConfig = field(default_factory=AgentConfig)
    """the neoRL agent"""
    log_every_seconds: float = 0.2
    """game seconds between TensorBoard scalar points"""
    value_map_every_minutes: float = 1.0
    """game minutes between TensorBoard images of the learned value map (0: never)"""
    checkpoint_every_seconds: float = 60.0
    """wall-clock seconds between checkpoints (resuming is exact from any of them)"""
    threads: int = 1
    """CPU threads for torch and the OVF kernels"""
    logger: str = "tensorboard"
    """torchrl logger of the run's logs: tensorboard, csv or wandb (offline)"""
    implementation: str | None = None
    """compiled (numba twins where the setup has them, the default) or reference (torch, torchrl
    and pymunk code only; the same results, slower); null: the process default
    (NEORL_TORCH_IMPLEMENTATION, else compiled)"""

    def validate(self) -> None:
        """Raise :class:`ConfigError` for a bad value."""
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ConfigError(f"name must be a non-empty string without '/', got {self.name!r}")
        require_integer("runs", self.runs, 1)
        if self.runs > MAX_RUNS:
            raise ConfigError(f"runs must be an integer in [1, {MAX_RUNS:,}], got runs={self.runs}")
        require_integer("seed", self.seed, 0)
        require_integer("threads", self.threads, 1)
        from neorl_torch.train.logs import check_logger

        check_logger(self.logger)
        if self.implementation is not None:
            require_choice("implementation", self.implementation, IMPLEMENTATIONS)
        require_range("minutes", self.minutes, 0, MAX_MINUTES, low_open=True)
        require_range("batch_seconds", self.batch_seconds, 0, math.inf, low_open=True)
        require_range("log_every_seconds", self.log_every_seconds, 0, math.inf, low_open=True)
        require_range("value_map_every_minutes", self.value_map_every_minutes, 0, math.inf)
        require_range("checkpoint_every_seconds", self.checkpoint_every_seconds, 0, math.inf)
        try:
            env = self.world_config()
        except ValueError as error:
            raise ConfigError(f"env: {error}") from None
        steps = self.batch_seconds * env.steps_per_second
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ConfigError(
                f"batch_seconds must be a whole number of game steps "
                f"(1 / {env.steps_per_second} s each), got batch_seconds={self.batch_seconds!r}"
            )
        self.agent.validate()

    def world_config(self) -> WaterWorldConfig:
        """The WaterWorldConfig of ``env`` (raises ValueError for bad fields)."""
        return world_config("waterworld", self.env)

    @property
    def steps_per_batch(self) -> int:
        """Game steps per collector batch."""
        return steps_per_batch(self.batch_seconds, self.world_config().steps_per_second)

    @property
    def total_steps(self) -> int:
        """Game steps per run, rounded up to whole batches."""
        return total_steps(self.minutes, self.world_config().steps_per_second,
                           self.steps_per_batch)


def load_train_config(path: str | Path, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Read a training config from YAML and validate it.

    Args:
        path: the YAML file.
        overrides: top-level keys to replace after reading (e.g. ``{"runs": 2}``).
    """
    data = read_yaml(path)
    data.update(overrides or {})
    try:
        config = from_dict(TrainConfig, data)
        config.validate()
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None
    return config


