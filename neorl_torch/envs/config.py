"""The parameters of the tasks, validated: WaterWorld's and the water maze's (on its engine).

One dataclass per task, shared by every face of its env; importing this module loads neither
torch nor the physics.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Bounds past which a world passes every other check and then cannot run: the side of the world
#: in px (a frame is drawn at one pixel per px), game steps a second, creeps a world (each adds
#: 5 entries to the observation and a pairwise contact test a step).
MAX_WORLD_SIZE = 10_000.0
MAX_STEPS_PER_SECOND = 10_000
MAX_CREEPS = 1000
#: Most pixels a side of the water maze's observation image.
MAX_IMAGE_SIZE = 1024


@dataclass(frozen=True)
class WaterWorldConfig:
    """WaterWorld parameters (after the PyGame Learning Environment's defaults).

    Units are pixels and game seconds. Fields left at ``None`` are derived from ``world_size`` as
    PLE derives them. Every value is checked on construction; a bad one raises ``ValueError``
    naming the field, its value and the allowed range.
    """

    world_size: float = 250.0
    """side of the square world (px)"""
    steps_per_second: int = 50
    """game steps per second of game time; dt = 1 / steps_per_second (s)"""
    num_creeps: int = 3
    """creeps alive at any time"""
    radius: float | None = None
    """radius of every body (px); default round(0.047 * world_size)"""
    agent_acceleration: float | None = None
    """velocity added per step by an action (px/s, not scaled by dt, as PLE does); default
    0.25 * world_size"""
    agent_damping: float = 0.975
    """factor applied to the agent's velocity on every step it does not hit a wall"""
    creep_max_speed: float | None = None
    """creep speeds are uniform in [0, creep_max_speed) (px/s); default 0.25 * world_size"""
    green_probability: float = 0.5
    """probability that a spawned creep is green"""
    green_reward: float = 1.0
    """reward for catching a green creep"""
    red_reward: float = -1.0
    """reward for catching a red creep"""

    def __post_init__(self) -> None:
        _require(self, "world_size", lambda v: 0 < v <= MAX_WORLD_SIZE,
                 f"a number in (0, {MAX_WORLD_SIZE}] (px)")
        if not isinstance(self.steps_per_second, int) or isinstance(self.steps_per_second, bool):
            _fail("steps_per_second", self.steps_per_second, "an integer >= 1")
        _require(self, "steps_per_second", lambda v: 1 <= v <= MAX_STEPS_PER_SECOND,
                 f"an integer in [1, {MAX_STEPS_PER_SECOND}]")
        if not isinstance(self.num_creeps, int) or isinstance(self.num_creeps, bool):
            _fail("num_creeps", self.num_creeps, "an integer >= 1")
        _require(self, "num_creeps", lambda v: 1 <= v <= MAX_CREEPS,
                 f"an integer in [1, {MAX_CREEPS}]")
        # Derived defaults; object.__setattr__ because the dataclass is frozen.
        if self.radius is None:
            object.__setattr__(self, "radius", float(round(0.047 * self.world_size)))
        if self.agent_acceleration is None:
            object.__setattr__(self, "agent_acceleration", 0.25 * self.world_size)
        if self.creep_max_speed is None:
            object.__setattr__(self, "creep_max_speed", 0.25 * self.world_size)
        # Creeps spawn in [1.5 r, W - 1.5 r]; that interval must not be empty.
        _require(
            self, "radius", lambda v: 0 < v < self.world_size / 3,
            f"a number in (0, world_size / 3) = (0, {self.world_size / 3:g})",
        )
        _require(self, "agent_acceleration", lambda v: v > 0, "a finite number > 0")
        _require(self, "agent_damping", lambda v: 0 < v <= 1, "a number in (0, 1]")
        _require(self, "creep_max_speed", lambda v: v >= 0, "a finite number >= 0")
        _require(self, "green_probability", lambda v: 0 < v <= 1, "a number in (0, 1]")
        _require(self, "green_reward", lambda v: True, "a finite number")
        _require(self, "red_reward", lambda v: True, "a finite number")

    @property
    def dt(self) -> float:
        """Game seconds per step."""
        return 1.0 / self.steps_per_second

    @property
    def observation_size(self) -> int:
        """Length of the flat observation: agent x, y, vx, vy, then per creep x, y, vx, vy, kind."""
        return 4 + 5 * self.num_creeps

    @property
    def max_agent_speed(self) -> float:
        """An upper bound of the agent's speed per axis (px/s), for observation bounds."""
        a, d = self.agent_acceleration, self.agent_damping
        if d < 1:
            # Fixed point of v <- d * (v + a), never reached from below.
            return a * d / (1 - d)
        # Without damping the speed grows until a wall stops it: crossing the world from rest
        # takes n steps with a * dt * n^2 / 2 >= world_size, so the speed stays below a * (n + 1).
        n = math.ceil(math.sqrt(2 * self.world_size / (a * self.dt)))
        return a * (n + 1)

    def replace(self, **changes: object) -> WaterWorldConfig:
        """A copy with some fields changed (derived fields are derived again unless given)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for derived in ("radius", "agent_acceleration", "creep_max_speed"):
            if "world_size" in changes and derived not in changes:
                fields[derived] = None
        fields.update(changes)
        return WaterWorldConfig(**fields)


def _fail(name: str, value: object, allowed: str) -> None:
    raise ValueError(f"WaterWorldConfig.{name} must be {allowed}, got {name}={value!r}")


def _require(
    config: WaterWorldConfig, name: str, ok: Callable[[float], bool], allowed: str
) -> None:
    value = getattr(config, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(name, value, allowed)
    if not ok(value):
        _fail(name, value, allowed)


@dataclass(frozen=True)
class WaterMazeConfig:
    """Parameters of the water maze (WaterWorld's units and physics).

    Every value is checked on construction; a bad one raises ``ValueError`` naming the field, its
    value and the allowed range. Fields left at ``None`` are derived from ``world_size`` as
    WaterWorld derives them.
    """

    world_size: float = 250.0
    """side of the square arena (px)"""
    steps_per_second: int = 50
    """game steps per second of game time; dt = 1 / steps_per_second (s)"""
    platform_position: tuple[float, float] = (170.0, 80.0)
    """centre of the hidden platform (px); within [platform_radius, world_size - platform_radius]"""
    platform_radius: float | None = None
    """radius of the platform (px); default round(0.047 * world_size), WaterWorld's. The engine
    gives every body one radius, so the agent's disc has the same one: the agent reaches the
    platform when their centres are closer than 2 * platform_radius."""
    image_size: int = 32
    """side of the pixel observation (image pixels)"""
    trial_timeout_seconds: float | None = 60.0
    """game seconds after which an agent that has not found the platform restarts; None = never"""
    agent_acceleration: float | None = None
    """velocity added per step by an action (px/s, as WaterWorld); default 0.25 * world_size"""
    agent_damping: float = 0.975
    """factor applied to the agent's velocity on every step it does not hit a wall"""
    reward: float = 1.0
    """reward for reaching the platform"""

    def __post_init__(self) -> None:
        _maze_number(self, "world_size", lambda v: 0 < v <= MAX_WORLD_SIZE,
                     f"a number in (0, {MAX_WORLD_SIZE}] (px)")
        _maze_int(self, "steps_per_second", 1)
        _maze_number(self, "steps_per_second", lambda v: v <= MAX_STEPS_PER_SECOND,
                     f"an integer in [1, {MAX_STEPS_PER_SECOND}]")
        if self.platform_radius is None:
            object.__setattr__(self, "platform_radius", float(round(0.047 * self.world_size)))
        if self.agent_acceleration is None:
            object.__setattr__(self, "agent_acceleration", 0.25 * self.world_size)
        # An edge start must be able to lie off the platform: with r < W / 5 the corner farthest
        # from any platform position is more than 2 r away from it.
        _maze_number(
            self, "platform_radius", lambda v: 0 < v < self.world_size / 5,
            f"a number in (0, world_size / 5) = (0, {self.world_size / 5:g})",
        )
        r, W = self.platform_radius, self.world_size
        p = self.platform_position
        try:
            point = tuple(float(v) for v in p)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            point = ()
        if len(point) != 2 or not all(math.isfinite(v) for v in point) \
                or not all(r <= v <= W - r for v in point):
            _maze_fail("platform_position", p,
                  f"two finite numbers in [platform_radius, world_size - platform_radius] = "
                  f"[{r:g}, {W - r:g}] (px)")
        object.__setattr__(self, "platform_position", point)
        _maze_int(self, "image_size", 8)
        _maze_number(self, "image_size", lambda v: v <= MAX_IMAGE_SIZE,
                     f"an integer in [8, {MAX_IMAGE_SIZE}] (image pixels a side)")
        if self.trial_timeout_seconds is not None:
            _maze_number(
                self, "trial_timeout_seconds", lambda v: v * self.steps_per_second >= 1,
                f"None or a number of game seconds >= one step (1 / steps_per_second = "
                f"{1 / self.steps_per_second:g})",
            )
        _maze_number(self, "agent_acceleration", lambda v: v > 0, "a finite number > 0")
        _maze_number(self, "agent_damping", lambda v: 0 < v <= 1, "a number in (0, 1]")
        _maze_number(self, "reward", lambda v: True, "a finite number")

    @property
    def dt(self) -> float:
        """Game seconds per step."""
        return 1.0 / self.steps_per_second

    @property
    def timeout_steps(self) -> int | None:
        """The trial timeout in steps (rounded), or None."""
        if self.trial_timeout_seconds is None:
            return None
        return max(1, round(self.trial_timeout_seconds * self.steps_per_second))

    def engine_config(self) -> WaterWorldConfig:
        """The WaterWorld parameters of the maze: one green creep that never moves."""
        return WaterWorldConfig(
            world_size=self.world_size,
            steps_per_second=self.steps_per_second,
            num_creeps=1,
            radius=self.platform_radius,
            agent_acceleration=self.agent_acceleration,
            agent_damping=self.agent_damping,
            creep_max_speed=0.0,  # a respawned creep stands still until the maze moves it back
            green_probability=1.0,  # never red, so the engine never resets a board
            green_reward=self.reward,
        )

    def replace(self, **changes: object) -> WaterMazeConfig:
        """A copy with some fields changed (derived fields are derived again unless given)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for derived in ("platform_radius", "agent_acceleration"):
            if "world_size" in changes and derived not in changes:
                fields[derived] = None
        fields.update(changes)
        return WaterMazeConfig(**fields)


def _maze_fail(name: str, value: object, allowed: str) -> None:
    raise ValueError(f"WaterMazeConfig.{name} must be {allowed}, got {name}={value!r}")


def _maze_number(config: WaterMazeConfig, name: str, ok: Any, allowed: str) -> None:
    value = getattr(config, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not ok(value):
        _maze_fail(name, value, allowed)


def _maze_int(config: WaterMazeConfig, name: str, low: int) -> None:
    value = getattr(config, name)
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
        _maze_fail(name, value, f"an integer >= {low}")


class UnknownParameterError(TypeError, ValueError):
    """An env constructor got a keyword it does not know.

    A ``TypeError``, as Python raises for an unexpected keyword argument (clients such as torchrl's
    ``GymEnv`` try optional keywords such as ``frameskip`` and drop them on a ``TypeError``), and a
    ``ValueError`` like every other bad parameter of the project.
    """


def config_from(cls: type, config: object | None, params: dict[str, object]) -> object:
    """A config of dataclass ``cls``: ``config`` itself, or built from keyword fields ``params``.

    Used by every env face so that ``Env(config=...)`` and ``Env(world_size=..., ...)`` both work;
    giving both raises ``ValueError``; a field ``cls`` does not have raises
    :class:`UnknownParameterError` (a ``TypeError`` and a ``ValueError``) naming it.
    """
    if config is not None and not isinstance(config, cls):
        raise ValueError(
            f"config must be a {cls.__name__} (or pass its fields as keywords), got "
            f"config={config!r} of type {type(config).__name__}"
        )
    if config is not None and params:
        raise ValueError(
            f"pass either config or {cls.__name__} fields, not both; got config and "
            f"{sorted(params)}"
        )
    if config is not None:
        return config
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(params) - known)
    if unknown:
        raise UnknownParameterError(
            f"unknown {cls.__name__.removesuffix('Config')} parameters {unknown}: unexpected "
            f"keyword argument {unknown[0]!r}; allowed: {sorted(known)}"
        )
    return cls(**params)
