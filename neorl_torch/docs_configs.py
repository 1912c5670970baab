"""Write the config reference (``docs/configs.md``) from the typed configs themselves.

``python -m neorl_torch.docs_configs > docs/configs.md``: every section of a study config and of
a training config, with each field's type, default and docstring, read from the dataclasses
(the fields' docstrings are the documentation); ``tests/test_docs_configs.py`` fails when the
file is out of date.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any

from neorl_torch.agent.config import AgentConfig
from neorl_torch.baselines import dqn, linear_q, ppo, scripted
from neorl_torch.config import field_docs
from neorl_torch.envs.config import WaterMazeConfig, WaterWorldConfig
from neorl_torch.studies.arms import ARM_KINDS
from neorl_torch.studies.neorl_arm import NeoRLArmParams
from neorl_torch.studies.spec import ArmSpec, StudySpec
from neorl_torch.train.config import TrainConfig


def _type_name(hint: Any) -> str:
    """A field's type as a reader writes it in YAML terms (``float | null``, ``list[int]``)."""
    if hint is type(None):
        return "null"
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in args)
    if origin is not None:
        name = getattr(origin, "__name__", str(origin))
        return f"{name}[{', '.join(_type_name(a) for a in args)}]"
    return getattr(hint, "__name__", str(hint))


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
        if dataclasses.is_dataclass(value):
            return "(section below)"
    else:
        return "required"
    if value is None:
        return "`null`"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, tuple):
        value = list(value)
    return f"`{value!r}`".replace("'", '"')


def _fields(cls: type, names: list[str] | None = None) -> list[str]:
    """One line per field: name, type, default, docstring."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    lines = []
    for f in dataclasses.fields(cls):
        if names is not None and f.name not in names:
            continue
        lines.append(f"- `{f.name}` ({_type_name(hints[f.name])}, default {_default(f)}): "
                     f"{docs.get(f.name, '')}")
    return lines


def _section(title: str, cls: type, intro: str, names: list[str] | None = None) -> list[str]:
    return [f"{title}", "", intro, "", *_fields(cls, names), ""]


def reference() -> str:
    """The whole of ``docs/configs.md``."""
    out = [
        "# Config reference",
        "",
        "Every option of a study config (`neorl-torch study`) and of a training config",
        "(`neorl-torch train --config`), with its type and default. Generated from the typed",
        "configs by `python -m neorl_torch.docs_configs > docs/configs.md`; do not edit by hand",
        "(a test fails when this file is out of date). Unknown keys and bad values are refused",
        "with a message naming the key, the value and what is allowed. A bare name such as",
        "`quickstart` names a config shipped with the package ([`configs/`](../configs/),",
        "e.g. [`quickstart.yaml`](../configs/quickstart.yaml)).",
        "",
        "## Study config",
        "",
    ]
    out += _section("### Top level", StudySpec, "A study runs every arm on the same task, world "
                    "and budget of game time.")
    out += _section("### `arms[]`", ArmSpec, "One arm: a learner kind with its parameters. "
                    f"Kinds: {', '.join(f'`{k}`' for k in ARM_KINDS)}, `sb3` (any "
                    "Stable-Baselines3 algorithm, the `sb3` extra), or a kind from outside the "
                    "package, by import path or entry point ([arms.md](arms.md)). An arm may "
                    "instead "
                    "hold a `grid` (option, e.g. `agent.alpha`, -> list of values): it expands "
                    "into one arm per combination, which the study lists with `grid_of` and "
                    "`grid_point` set (`neorl_torch.studies.grid`).")
    out += _section("### `env` on task `waterworld`", WaterWorldConfig,
                    "WaterWorld's parameters (a field left at null is derived from `world_size`).")
    out += _section("### `env` on task `watermaze`", WaterMazeConfig,
                    "The Morris water maze on WaterWorld's engine.")
    out += ["## Arm parameters (`arms[].params`)", ""]
    out += _section("### kind `neorl`", NeoRLArmParams, "neoRL agents (both tasks).")
    out += _section("#### `params.agent` (also `agent` of a training config)", AgentConfig,
                    "The neoRL agent.")
    out += _section("### kind `dqn`", dqn.Args, "DQN, R independent Q-networks (both tasks; "
                    "observation `pixels` on the water maze only).", dqn.PARAMS)
    out += _section("### kind `ppo`", ppo.Args, "PPO with GAE, R independent policy and "
                    "value networks (both tasks; observation `pixels` on the water maze only; "
                    "docs/ppo.md).", ppo.PARAMS)
    out += _section("### kind `linear-q`", linear_q.Args, "Linear Q-learning on the NRES "
                    "features (WaterWorld).", linear_q.PARAMS)
    out += _section("### kind `chase`", scripted.Args, "The scripted chase-the-nearest-green "
                    "controller (WaterWorld).", scripted.CHASE_PARAMS)
    out += ["### kind `random`", "", "Uniform random actions (both tasks); no parameters.", ""]
    out += ["## Training config", ""]
    out += _section("### Top level", TrainConfig, "R independent neoRL runs on WaterWorld "
                    "(`env`: the WaterWorld fields above; `agent`: the section above).")
    return "\n".join(out)


if __name__ == "__main__":
    print(reference())
