"""Parameter grids in study configs: one arm per combination of option values.

An arm of a study config may carry ``grid:``, a mapping from one of its options (a key of its
``params``, dotted for nested ones: ``agent.alpha``) to a list of values::

    - name: PC+OVC
      kind: neorl
      params: {agent: {modalities: [pc, ovc]}}
      grid:
        agent.alpha: [0.05, 0.1]
        agent.gamma: [0.98, 0.99]

It expands, when the config is read, into one arm per combination (the grid's keys in the
config's order, the last one varying fastest), each with the arm's params and the combination's
values set, named after the arm and its values: ``PC+OVC alpha=0.05 gamma=0.98``,
``PC+OVC alpha=0.05 gamma=0.99``, ``PC+OVC alpha=0.1 gamma=0.98``, ``PC+OVC alpha=0.1 gamma=0.99``.
Names use an option's last part (``alpha``) unless two options of the grid share it, then the
whole dotted key; list values are joined with ``+`` (``modalities=pc+ovc``). An expanded arm is
an ordinary arm (own seed, run files and row in the tables) that also remembers its grid: study
``plot`` prints a table of every grid (one row per combination, a column per option) and, per
option, each value's mean final proficiency over the grid's other options.

A grid whose option the arm's kind does not know, or with an empty or non-list value, is refused
with a message naming it.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
from typing import Any

from neorl_torch.config import ConfigError
from neorl_torch.studies.arms import resolve_kind, validate_params

#: Most arms one grid expands into (each arm has its own runs, files and table row).
MAX_GRID_ARMS = 10_000


def format_value(value: Any) -> str:
    """A grid value as it appears in an arm's generated name."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "+".join(format_value(v) for v in value)
    if isinstance(value, dict):
        return json.dumps(value, separators=(",", ":"), sort_keys=True)
    return str(value)


def _set_option(params: dict[str, Any], key: str, value: Any, where: str) -> None:
    node = params
    parts = key.split(".")
    for depth, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            inner = ".".join(parts[: depth + 1])
            raise ConfigError(
                f"{where}: grid option {key!r} goes into params.{inner}, which is not a "
                f"mapping (it is {child!r})"
            )
        node = child
    node[parts[-1]] = copy.deepcopy(value)


def _short_names(keys: list[str]) -> dict[str, str]:
    last = [key.rsplit(".", 1)[-1] for key in keys]
    return {key: short if last.count(short) == 1 else key
            for key, short in zip(keys, last, strict=True)}


def expand_arm(arm: dict[str, Any], where: str, task: str) -> list[dict[str, Any]]:
    """The arms a config arm stands for: itself, or one per combination of its ``grid``.

    Args:
        arm: the arm as the config gives it (a mapping with ``name``, ``kind``, ...).
        where: how messages name it (``arms[2]``).
        task: the study's task (options are checked against the kind's for this task).

    Returns:
        Arm mappings without ``grid``; expanded ones carry ``grid_of`` (the config arm's name)
        and ``grid_point`` (option -> value).
    """
    if "grid" not in arm:
        return [arm]

    grid, name, kind = arm["grid"], arm.get("name"), arm.get("kind")
    where = f"arm {name!r}" if isinstance(name, str) else where
    if not isinstance(grid, dict) or not grid:
        raise ConfigError(f"{where}: grid must be a mapping of option -> list of values, "
                          f"got grid={grid!r}")
    base = arm.get("params") or {}
    if not isinstance(base, dict):
        raise ConfigError(f"{where}: params must be a mapping, got {base!r}")
    for key, values in grid.items():
        if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
            raise ConfigError(f"{where}: grid option names must be keys of params (dotted for "
                              f"nested ones, e.g. agent.alpha), got {key!r}")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}: grid.{key} must be a non-empty list of values, got "
                              f"{values!r}")
        if _kind_loads(kind, where):
            params = copy.deepcopy(base)
            _set_option(params, key, values[0], where)
            try:
                validate_params(kind, params, f"{where} params", task)
            except (ConfigError, ValueError) as error:
                raise ConfigError(f"{where}: grid option {key!r} is refused: {error}") from None
    keys = list(grid)
    combinations = math.prod(len(grid[key]) for key in keys)
    if combinations > MAX_GRID_ARMS:
        raise ConfigError(
            f"{where}: grid makes {combinations:,} arms ("
            + " x ".join(str(len(grid[key])) for key in keys)
            + f"); at most {MAX_GRID_ARMS:,} per study"
        )
    short = _short_names(keys)
    arms = []
    for combination in itertools.product(*(grid[key] for key in keys)):
        params = copy.deepcopy(base)
        for key, value in zip(keys, combination, strict=True):
            _set_option(params, key, value, where)
        label = " ".join(f"{short[key]}={format_value(value)}"
                         for key, value in zip(keys, combination, strict=True))
        expanded = {k: v for k, v in arm.items() if k != "grid"}
        expanded.update(name=f"{name} {label}", params=params, grid_of=name,
                        grid_point=dict(zip(keys, combination, strict=True)))
        arms.append(expanded)
    return arms


def grid_tables(rows: list[dict[str, Any]], arms: list[Any]) -> str:
    """Markdown: per grid, a row per combination, then per option the mean over the others.

    Args:
        rows: the study's summary rows (``arm``, ``final_proficiency``, ``interval95``, ...).
        arms: the study's ArmSpecs (their ``grid_of`` and ``grid_point``).

    Returns:
        "" when no arm came from a grid.
    """
    by_name = {row["arm"]: row for row in rows}
    groups: dict[str, list[Any]] = {}
    for arm in arms:
        if arm.grid_of:
            groups.setdefault(arm.grid_of, []).append(arm)
    if not groups:
        return ""
    lines: list[str] = []
    for group, members in groups.items():
        keys = list(members[0].grid_point)
        lines += [f"# grid {group}: final R/s (last 10 % of game time) per setting", "",
                  "| " + " | ".join(keys) + " | runs | final R/s | 95 % interval |",
                  "|" + "---:|" * (len(keys) + 3)]
        scores = {}
        for arm in members:
            row = by_name.get(arm.name, {})
            score = row.get("final_proficiency", math.nan)
            scores[arm.name] = score
            cells = [format_value(arm.grid_point[key]) for key in keys]
            if math.isnan(score):
                cells += [str(row.get("runs", 0)), "", ""]
            else:
                cells += [str(row["runs"]), f"{score:.3f}", f"± {row['interval95']:.3f}"]
            lines.append("| " + " | ".join(cells) + " |")
        finished = {name: s for name, s in scores.items() if not math.isnan(s)}
        if finished:
            best = max(finished, key=finished.get)
            lines += ["", f"best: {best} ({finished[best]:.3f} R/s)"]
        for key in keys:
            lines += ["", f"## {group}: per {key} (mean over the grid's other options)", "",
                      f"| {key} | settings | mean final R/s | best final R/s | best setting |",
                      "|---:|---:|---:|---:|---|"]
            values: list[Any] = []
            for arm in members:
                if arm.grid_point[key] not in values:
                    values.append(arm.grid_point[key])
            for value in values:
                names = [a.name for a in members if a.grid_point[key] == value]
                done = [n for n in names if n in finished]
                if not done:
                    lines.append(f"| {format_value(value)} | 0/{len(names)} | | | |")
                    continue
                top = max(done, key=finished.get)
                mean = sum(finished[n] for n in done) / len(done)
                count = f"{len(done)}" + ("" if len(done) == len(names) else f"/{len(names)}")
                lines.append(f"| {format_value(value)} | {count} | {mean:.3f} | "
                             f"{finished[top]:.3f} | {top} |")
        lines.append("")
    return "\n".join(lines)


def _kind_loads(kind: Any, where: str) -> bool:
    """Whether ``kind`` names a kind that loads (if not, the study's check says why)."""
    try:
        resolve_kind(kind, where)
    except ConfigError:
        return False
    return True
