"""Plumbing the baselines share: typed parameters and their checks, seeds, the CLI.

Nothing here is part of any algorithm. Every baseline's ``Args`` is a dataclass: the fields of
:class:`CommonArgs` (the chunk's and the script's: runs, minutes, seed ...), then its algorithm
fields, which are the arm's ``params``. An algorithm field is declared with :func:`param`: its
type hint and the range or choices it allows, so :func:`params_from_dict` checks a ``params``
mapping field by field (as :func:`neorl_torch.config.from_dict` checks the neoRL arm's config)
and builds the typed ``Args``; each arm's ``validate`` adds the checks that tie fields together.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import typing
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from neorl_torch.compiled import from_alias, note_fallback, resolve
from neorl_torch.config import field_docs
from neorl_torch.envs.tasks import world_config
from neorl_torch.threads import use_threads
from neorl_torch.train.chunks import ArmResult, ChunkRequest
from neorl_torch.train.metrics import (
    BIN_SECONDS,
    final_proficiency,
    reward_rate,
)


# ---------------------------------------------------------------------------- typed parameters
def common(default: Any) -> Any:
    """An ``Args`` field that belongs to the run (runs, minutes, seed ...), not to ``params``."""
    return dataclasses.field(default=default, metadata={"param": False})


@dataclasses.dataclass(frozen=True)
class Allowed:
    """What an algorithm field allows beyond its type hint (:func:`param`).

    Numbers (``int`` and ``float`` fields) lie in the interval from ``low`` to ``high`` (each
    end closed unless ``low_open`` / ``high_open``); ``choices`` (str and int fields) lists the
    allowed values, and ``why`` says in the error why only they are.
    """

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    choices: tuple[Any, ...] | None = None
    why: str = ""


def param(default: Any, **allowed: Any) -> Any:
    """An algorithm field of an ``Args`` dataclass (one of the arm's ``params``).

    Args:
        default: its default value.
        **allowed: :class:`Allowed`'s fields, e.g. ``low=0, low_open=True`` (a number > 0) or
            ``choices=("vector", "nres")``; none: any value of the field's type.
    """
    return dataclasses.field(default=default, metadata={"param": True,
                                                        "allowed": Allowed(**allowed)})


@dataclasses.dataclass
class CommonArgs:
    """The fields every baseline's ``Args`` starts with (the common arguments).

    They are the chunk's and the script's, not the arm's ``params``: a study sets them from its
    runs, minutes, seed and workers.
    """

    runs: int = common(4)
    """independent runs (agents, each in its own world), batched"""
    minutes: float = common(15.0)
    """game minutes per run"""
    seed: int = common(1)
    """seed of the arm; run r draws from (seed, r)"""
    threads: int = common(1)
    """CPU threads for torch"""
    tb_dir: str | None = common(None)
    """TensorBoard folder (none: no logs)"""
    task: str = common("waterworld")
    """waterworld or watermaze (script only; the arm kind names the tasks it runs on)"""


def algorithm_fields(args_cls: type) -> list[str]:
    """Names of the ``Args`` fields that are an arm's ``params`` (after the common ones)."""
    return [f.name for f in dataclasses.fields(args_cls) if f.metadata.get("param", True)]


def params_from_dict(args_cls: type, params: dict[str, Any], where: str) -> Any:
    """The typed ``Args`` of an arm's ``params``, each given field checked against its type.

    Unknown keys, values of the wrong type (a bool is not a number, 0.5 not an integer) and
    values outside what the field's :func:`param` allows raise :class:`ConfigError`, naming
    the key, what is allowed and the value, e.g. ``"arm DQN.params.lr must be a number > 0, got
    -1"``. The values are kept as given.
    """
    check_keys(params, algorithm_fields(args_cls), where)
    hints = typing.get_type_hints(args_cls)
    for f in dataclasses.fields(args_cls):
        if f.name in params and f.metadata.get("param", True):
            _check_field(params, f.name, where, hints[f.name],
                         f.metadata.get("allowed", Allowed()))
    return args_cls(**params)


def _check_field(params: dict[str, Any], key: str, where: str, hint: Any,
                 allowed: Allowed) -> None:
    """Raise ConfigError unless ``params[key]`` fits its type hint and ``allowed``."""
    options = [h for h in typing.get_args(hint) if h is not type(None)] or [hint]
    optional = type(None) in typing.get_args(hint)
    if optional and params[key] is None:
        return
    base = options[0]
    if base is bool:
        check_bool(params, key, where)
    elif allowed.choices is not None:
        check_choice(params, key, where, allowed.choices, allowed.why,
                     integer=base is int)
    elif base in (int, float):
        check_number(params, key, where, allowed.low, allowed.high, low_open=allowed.low_open,
                     high_open=allowed.high_open, integer=base is int, optional=optional)
    elif not isinstance(params[key], base):
        from neorl_torch.config import ConfigError

        raise ConfigError(f"{where}.{key} must be a {base.__name__}, got {params[key]!r}")


# ---------------------------------------------------------------------------- value checks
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


def check_choice(params: dict[str, Any], key: str, where: str, choices: tuple[Any, ...],
                 why: str = "", integer: bool = False) -> None:
    """Raise ConfigError unless ``params[key]`` (if present) is one of ``choices``.

    ``why`` (shown in brackets) says why only they are; ``integer``: the choices are integers,
    and neither a bool (``True == 1``) nor a float (``5.0 == 5``) is one of them.
    """
    from neorl_torch.config import ConfigError

    if key not in params:
        return
    value = params[key]
    if value not in choices or (integer and (isinstance(value, bool) or not isinstance(
            value, (int, np.integer)))):
        because = f" ({why})" if why else ""
        raise ConfigError(f"{where}.{key} must be one of {list(choices)}{because}, got {value!r}")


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
def runs_compiled_loop(
    request: ChunkRequest, implementation: str | None, lean: bool | None, arm: str
) -> bool:
    """Whether a chunk of a cheap arm runs its compiled loop (:mod:`neorl_torch.compiled`).

    ``implementation`` (None: the process default) decides; ``lean`` is its deprecated alias
    (False: the reference loop). The compiled loops run on the CPU only: on another device the
    reference loop runs, and a warning says so once.
    """
    implementation = resolve(from_alias(
        implementation, "lean", lean, {True: "compiled", False: "reference"}, stacklevel=4))
    if implementation == "reference":
        return False
    if (request.device or "cpu") != "cpu":
        note_fallback(f"{arm} (the torchrl loop, not the compiled loop)",
                      f"the chunk's device is {request.device}, the compiled loop runs on the CPU")
        return False
    return True


def torch_seed(seed: int, purpose: str) -> int:
    """A seed for a ``torch.Generator`` from the arm's seed and a purpose.

    It does not depend on the run ids, so draws shared by all runs of a chunk (such as replay
    sample indices) are the same in every chunk of the arm.
    """
    tag = int.from_bytes(purpose.encode()[:8].ljust(8, b"\0"), "little") & 0x7FFFFFFF
    return int(np.random.SeedSequence(seed, spawn_key=(tag,)).generate_state(1, np.uint64)[0] >> 1)


def run_generators(seed: int, run_ids: list[int], purpose: str) -> list[torch.Generator]:
    """One ``torch.Generator`` per run, seeded from (seed, run id, purpose)."""
    from neorl_torch.agent.random import run_keys

    return [torch.Generator().manual_seed(int(k)) for k in run_keys(seed, run_ids, purpose)]


# ---------------------------------------------------------------------------- CLI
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
    docs: dict[str, str] = {}
    for klass in reversed(args_cls.__mro__):  # the common fields' docs are CommonArgs'
        if dataclasses.is_dataclass(klass):
            docs.update(field_docs(klass))
    for f in dataclasses.fields(args_cls):
        flag = "--" + f.name.replace("_", "-")
        if hints[f.name] is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                                help=docs.get(f.name, ""))
        else:
            parser.add_argument(flag, type=_parser_for(hints[f.name]), default=f.default,
                                help=docs.get(f.name, ""), metavar=f.name.upper())
    return args_cls(**vars(parser.parse_args(argv)))


def run_script(
    kind: str,
    args: Any,
    run: Callable[[ChunkRequest], ArmResult],
    validate: Callable[[dict[str, Any], str, str], Any],
    params: dict[str, Any] | None = None,
) -> ArmResult:
    """Run ``args.runs`` runs of an arm kind as one chunk and print their proficiency.

    The chunk goes through the arm interface (the kind's ``validate``, then ``run``); ``params``
    defaults to the algorithm fields of ``args``. ``args.task`` (if the ``Args`` have it) picks
    the task: WaterWorld or the water maze, each with its default config.
    """
    from pathlib import Path

    if params is None:
        params = {name: getattr(args, name) for name in algorithm_fields(type(args))}
    task = getattr(args, "task", "waterworld")
    validate(params, f"arm {kind}.params", task)
    world = world_config(task)  # the task's default world
    request = ChunkRequest(
        arm=kind,
        kind=kind,
        params=params,
        run_ids=list(range(args.runs)),
        seed=args.seed,
        minutes=args.minutes,
        tb_dir=Path(args.tb_dir) if args.tb_dir else None,
        device=getattr(args, "device", None),
        threads=args.threads,
        world=world,
        task=task,
    )
    use_threads(request.threads)
    result = run(request)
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
