"""The tasks by name: a task is its world config class, and ``env`` fields configure it.

A study's or a chunk's ``task`` (``"waterworld"`` or ``"watermaze"``) picks the class and its
``env`` mapping gives the fields; :func:`world_config` is the one place that turns the two into
the world every arm of the study runs in.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from neorl_torch.config import ConfigError
from neorl_torch.envs.config import WaterMazeConfig, WaterWorldConfig

#: The world config of either task.
WorldConfig = WaterWorldConfig | WaterMazeConfig

#: Task name -> its world config class.
TASK_CONFIGS: dict[str, type] = {"waterworld": WaterWorldConfig, "watermaze": WaterMazeConfig}

#: The tasks a study can run: WaterWorld and the water maze built on its engine.
TASKS = tuple(TASK_CONFIGS)


def world_config(task: str, env: dict[str, Any] | None = None, where: str = "env") -> WorldConfig:
    """The world of ``task`` with the fields of ``env`` (the rest at their defaults).

    Raises:
        ConfigError: for an unknown task or an unknown field (named with ``where``).
        ValueError: for a bad value (the config class names the field, its value, the range).
    """
    if task not in TASK_CONFIGS:
        raise ConfigError(f"task must be one of {list(TASKS)}, got task={task!r}")
    cls = TASK_CONFIGS[task]
    known = {f.name for f in dataclasses.fields(cls)}
    fields = dict(env or {})
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) {where}.{unknown[0]}; allowed: {sorted(known)}")
    if isinstance(fields.get("platform_position"), list):
        fields["platform_position"] = tuple(fields["platform_position"])
    return cls(**fields)
