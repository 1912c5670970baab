"""Typed configuration of a neoRL training run, read from YAML with strict checking.

Every section is a dataclass whose fields carry their unit in a docstring. Unknown keys and bad
values raise :class:`ConfigError`, naming the key (with its section), the value and what is
allowed. ``configs/*.yaml`` use the same field names.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.nres.tile_map import PAPER_RESOLUTIONS
from neorl_torch.ovf import BACKENDS, COUPLINGS

MODALITY_NAMES = ("pc", "ovc")


class ConfigError(ValueError):
    """A configuration key or value is not allowed."""


@dataclass
class AgentConfig:
    """The neoRL agent (DESIGN.md sections 3-6)."""

    modalities: list[str] = field(default_factory=lambda: ["pc", "ovc"])
    """NRES modalities the agent navigates by: any of "pc" (place cells), "ovc" (object vector)"""
    resolutions: list[int] = field(default_factory=lambda: list(PAPER_RESOLUTIONS))
    """tile map resolutions N (N x N tiles each)"""
    coupling: str = "per-map"
    """"per-map" (each resolution a tabular learner) or "all-maps" (tile coding)"""
    alpha: float = 0.05
    """TD step size"""
    gamma: float = 0.99
    """discount of every OVF, per game step"""
    epsilon: float = 0.02
    """exploration rate: probability of a uniformly random action per step"""
    desire: list[float] = field(default_factory=lambda: [1.0, -1.0])
    """anticipated reward (desire) of a green and of a red creep"""
    velocity_resolutions: list[int] | None = None
    """add a velocity map (speed cells) of the agent's velocity with these resolutions"""
    velocity_range: float = 1000.0
    """the velocity map covers [-velocity_range, velocity_range]^2 (px/s)"""
    backend: str = "auto"
    """OVF kernels: auto (numba if installed), numba or torch"""

    def validate(self, where: str = "agent") -> None:
        """Raise :class:`ConfigError` for a bad value."""
        if not self.modalities or any(m not in MODALITY_NAMES for m in self.modalities) \
                or len(set(self.modalities)) != len(self.modalities):
            raise ConfigError(
                f"{where}.modalities must be distinct names from {list(MODALITY_NAMES)}, "
                f"got {self.modalities!r}"
            )
        _check_resolutions(f"{where}.resolutions", self.resolutions)
        if self.velocity_resolutions is not None:
            _check_resolutions(f"{where}.velocity_resolutions", self.velocity_resolutions)
        _choice(f"{where}.coupling", self.coupling, COUPLINGS)
        _choice(f"{where}.backend", self.backend, BACKENDS)
        _range(f"{where}.alpha", self.alpha, 0, 1, low_open=True)
        _range(f"{where}.gamma", self.gamma, 0, 1, high_open=True)
        _range(f"{where}.epsilon", self.epsilon, 0, 1)
        _range(f"{where}.velocity_range", self.velocity_range, 0, math.inf, low_open=True)
        if len(self.desire) != 2 or not all(_is_number(d) for d in self.desire):
            raise ConfigError(
                f"{where}.desire must be two numbers (green, red), got {self.desire!r}"
            )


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
    batch_seconds: float = 0.2
    """game seconds per collector batch; the OVFs learn from each batch as it arrives"""
    env: dict[str, Any] = field(default_factory=dict)
    """WaterWorld parameters (WaterWorldConfig fields); empty for the DESIGN defaults"""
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

    def validate(self) -> None:
        """Raise :class:`ConfigError` for a bad value."""
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ConfigError(f"name must be a non-empty string without '/', got {self.name!r}")
        _integer("runs", self.runs, 1)
        _integer("seed", self.seed, 0)
        _integer("threads", self.threads, 1)
        _range("minutes", self.minutes, 0, math.inf, low_open=True)
        _range("batch_seconds", self.batch_seconds, 0, math.inf, low_open=True)
        _range("log_every_seconds", self.log_every_seconds, 0, math.inf, low_open=True)
        _range("value_map_every_minutes", self.value_map_every_minutes, 0, math.inf)
        _range("checkpoint_every_seconds", self.checkpoint_every_seconds, 0, math.inf)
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
        known = {f.name for f in dataclasses.fields(WaterWorldConfig)}
        unknown = sorted(set(self.env) - known)
        if unknown:
            raise ConfigError(f"unknown key(s) env.{unknown[0]}; allowed: {sorted(known)}")
        return WaterWorldConfig(**self.env)

    @property
    def steps_per_batch(self) -> int:
        """Game steps per collector batch."""
        return round(self.batch_seconds * self.world_config().steps_per_second)

    @property
    def total_steps(self) -> int:
        """Game steps per run, rounded up to whole batches."""
        steps = self.minutes * 60 * self.world_config().steps_per_second
        return math.ceil(steps / self.steps_per_batch - 1e-9) * self.steps_per_batch


def from_dict(cls: type, data: dict[str, Any], where: str = "") -> Any:
    """Build dataclass ``cls`` from a dict, recursively, rejecting unknown keys."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'} must be a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    unknown = [k for k in data if k not in fields]
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(
            f"unknown key {prefix}{unknown[0]!s}; allowed keys{' in ' + where if where else ''}: "
            f"{sorted(fields)}"
        )
    values = {}
    for key, value in data.items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint):
            value = from_dict(hint, value or {}, f"{where}.{key}" if where else key)
        else:
            value = _coerce(f"{where}.{key}" if where else key, value, hint)
        values[key] = value
    return cls(**values)


def load_train_config(path: str | Path, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Read a training config from YAML and validate it.

    Args:
        path: the YAML file.
        overrides: top-level keys to replace after reading (e.g. ``{"runs": 2}``).
    """
    data = read_yaml(path)
    data.update(overrides or {})
    config = from_dict(TrainConfig, data)
    config.validate()
    return config


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping; a missing file or a non-mapping raises :class:`ConfigError`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    with path.open() as handle:
        data = yaml.safe_load(handle) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(path)!r} must hold a mapping of keys")
    return data


def to_dict(config: Any) -> dict[str, Any]:
    """A dataclass config as plain dicts and lists (for YAML, hparams, comparisons)."""
    return dataclasses.asdict(config)


# ---------------------------------------------------------------------- checks
def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _coerce(name: str, value: Any, hint: Any) -> Any:
    """Light type checking of YAML scalars and lists against the field's annotation."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is float and _is_number(value):
        return float(value)
    if hint is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if hint is str and isinstance(value, str):
        return value
    if origin is list and isinstance(value, (list, tuple)):
        return [_coerce(f"{name}[{i}]", v, args[0]) for i, v in enumerate(value)]
    if origin is dict and isinstance(value, dict):
        return dict(value)
    wanted = getattr(hint, "__name__", str(hint))
    raise ConfigError(f"{name} must be {wanted}, got {value!r}")


def _check_resolutions(name: str, values: list[int]) -> None:
    if not values or any(not isinstance(n, int) or n < 1 for n in values) \
            or len(set(values)) != len(values):
        raise ConfigError(f"{name} must be distinct positive integers, got {values!r}")


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(f"{name} must be one of {list(allowed)}, got {value!r}")


def _integer(name: str, value: Any, low: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ConfigError(f"{name} must be an integer >= {low}, got {name}={value!r}")


def _range(
    name: str, value: Any, low: float, high: float, low_open: bool = False, high_open: bool = False
) -> None:
    ok = _is_number(value)
    ok = ok and (value > low if low_open else value >= low)
    ok = ok and (value < high if high_open else value <= high)
    if not ok:
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ConfigError(f"{name} must be a number in {interval}, got {name}={value!r}")
