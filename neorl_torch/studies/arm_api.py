"""The arm-kind protocol, version 1: what a learner kind is, for the built-in kinds and yours alike.

A study arm names its kind (``kind:`` in the config) in one of three ways:

- a built-in name (``neorl``, ``dqn``, ...): :data:`neorl_torch.studies.arms.ARM_KINDS`;
- a name that an installed package registers under the entry-point group ``neorl_torch.arms``
  (:data:`ENTRY_POINT_GROUP`; neorl-torch registers its own built-ins there too, in its
  ``pyproject.toml``);
- an import path ``"package.module:object"`` (``object`` may be dotted: ``module:Class.attr``).

The object found is an *arm kind* when it has (a class is instantiated without arguments first):

=================  ===========================================================================
``api_version``    int, :data:`ARM_API_VERSION` (1): the protocol the kind was written for
``run``            ``run(request: ChunkRequest) -> ArmResult``: run the chunk's runs
                   (``request.run_ids``, world r drawn from ``(request.seed, r)``) for
                   ``request.minutes`` game minutes and hand back each run's reward summed in
                   0.2 s bins of game time (``ArmResult.rewards``, [R, minutes * 300])
``validate``       optional, ``validate(params, where, task)``: raise
                   :class:`~neorl_torch.config.ConfigError` naming a bad key of ``params`` (a
                   message starting with ``where``), or the task the kind cannot run on; called
                   before any run of the study starts
``cost``           optional, ``cost(params) -> ChunkCost``: CPU seconds per game minute of a
                   chunk, so the runner sizes chunks and estimates the wall time
                   (:data:`DEFAULT_CHUNK_COST` when missing)
=================  ===========================================================================

:func:`check_arm_kind` holds an object to this before the first chunk; :func:`load_object` loads
an import path. Both raise :class:`~neorl_torch.config.ConfigError` naming what is missing.
The runner's side of the contract (what ``request`` holds, what a runner must do) is
:mod:`neorl_torch.train.chunks`; docs/arms.md walks through writing a kind, and
:mod:`neorl_torch.train.scored_env` scores a learner that owns its training loop.

A new protocol version would add what it needs and bump :data:`ARM_API_VERSION`; a kind that
names another version is refused, with the versions this neorl-torch runs.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import EntryPoint
from typing import Any

from neorl_torch.config import ConfigError
from neorl_torch.train.chunks import ArmResult, ChunkRequest

#: The version of this protocol; a kind states the one it was written for in ``api_version``.
ARM_API_VERSION = 1
#: The Python entry-point group under which packages register arm kinds by name.
ENTRY_POINT_GROUP = "neorl_torch.arms"

__all__ = [
    "ARM_API_VERSION",
    "DEFAULT_CHUNK_COST",
    "ENTRY_POINT_GROUP",
    "ArmKind",
    "ArmResult",
    "ChunkCost",
    "ChunkRequest",
    "check_arm_kind",
    "load_object",
]


@dataclass(frozen=True)
class ChunkCost:
    """What a chunk of an arm kind costs: CPU seconds per game minute, ``fixed + runs * per_run``.

    ``fixed`` is what each step of a chunk pays whatever its runs (the loop's Python, kernel
    calls, the env's bookkeeping), ``per_run`` what each run adds (its physics, features,
    weights). The study runner sizes chunks with it (few large chunks where ``fixed`` dominates,
    enough to keep every worker busy) and starts the costliest first. Run r of an arm draws from
    (seed, r) only, so how runs are chunked does not change the runs of neoRL, linear Q, random
    and chase (bit for bit); DQN's agree in distribution, not in every bit (see
    :func:`~neorl_torch.studies.runner.plan_chunk_runs`).

    Attributes:
        fixed (float): CPU s per game minute of a chunk, whatever its runs.
        per_run (float): CPU s per game minute of each run.
        max_runs (int): most runs in one chunk: past it a run costs more (caches) or the
            chunk's memory grows too large (replays, the recommended agent's weights).
    """

    fixed: float
    per_run: float
    max_runs: int

    def seconds(self, runs: int, minutes: float) -> float:
        """Estimated CPU seconds of a chunk of ``runs`` runs of ``minutes`` game minutes."""
        return minutes * (self.fixed + runs * self.per_run)


#: for a kind that states no cost
DEFAULT_CHUNK_COST = ChunkCost(fixed=0.25, per_run=0.015, max_runs=25)


@dataclass(frozen=True)
class ArmKind:
    """A learner kind: its runner, the check of its parameters and its chunk cost.

    The built-in kinds are instances; an outside kind may be one too, or any object (or class)
    with the same attributes (see the module's table).

    Attributes:
        run (callable): ``run(request) -> ArmResult`` runs a chunk.
        validate (callable, optional): ``validate(params, where, task)`` raises
            :class:`~neorl_torch.config.ConfigError` naming a bad key, or the task the kind
            cannot run on, so a study is refused before any of its runs start.
        cost (callable, optional): ``cost(params) -> ChunkCost``.
        api_version (int): the protocol version, :data:`ARM_API_VERSION`.
    """

    run: Callable[[ChunkRequest], ArmResult]
    validate: Callable[[dict[str, Any], str, str], Any] | None = None
    cost: Callable[[dict[str, Any]], ChunkCost] | None = None
    api_version: int = ARM_API_VERSION


def load_object(path: str, where: str) -> Any:
    """The object an import path ``"package.module:object"`` names.

    Loaded as an entry point's value is (:class:`importlib.metadata.EntryPoint`), so an import
    path in a config and an entry point registered by a package resolve alike.

    Raises:
        ConfigError: naming ``where``, the path and why: a malformed path, a module that does
            not import (with the error it raised), or a missing attribute.
    """
    module, colon, attribute = path.partition(":")
    if not colon or not module or not attribute or any(
        not part.isidentifier() for part in [*module.split("."), *attribute.split(".")]
    ):
        raise ConfigError(
            f"{where}: kind {path!r} is not an import path; write 'package.module:object' "
            f"(dotted names, one colon)"
        )
    try:
        return EntryPoint(name=path, value=path, group=ENTRY_POINT_GROUP).load()
    except ModuleNotFoundError as error:
        raise ConfigError(
            f"{where}: kind {path!r}: module {module!r} does not import ({error}); is it "
            f"installed, or its folder on PYTHONPATH (for the study and its workers)?"
        ) from None
    except AttributeError as error:
        raise ConfigError(
            f"{where}: kind {path!r}: module {module!r} has no {attribute!r} ({error})"
        ) from None
    except Exception as error:  # the user's module raised on import: say what it raised
        raise ConfigError(
            f"{where}: kind {path!r}: importing module {module!r} raised "
            f"{type(error).__name__}: {error}"
        ) from None


def _accepts(function: Any, *arguments: Any) -> bool:
    """Whether ``function`` can be called with these positional arguments."""
    try:
        inspect.signature(function).bind(*arguments)
    except TypeError:
        return False
    except ValueError:  # no signature to read (some builtins): give it the benefit of the doubt
        return True
    return True


def check_arm_kind(obj: Any, where: str, source: str) -> Any:
    """``obj`` as an arm kind (a class instantiated first), or a ConfigError saying what is missing.

    Args:
        obj: what the kind's name or import path loaded.
        where (str): the arm, for the message (``"arm 'SB3 PPO'"``).
        source (str): where ``obj`` came from, for the message (``"import path 'm:K'"``).

    Raises:
        ConfigError: naming ``where``, ``source`` and the first thing that does not fit: no
            ``run``, a ``run`` that does not take one request, a ``validate`` that does not
            take ``(params, where, task)``, a ``cost`` that does not take ``(params)``, or an
            ``api_version`` other than :data:`ARM_API_VERSION`.
    """
    what = f"{where}: {source}"
    if inspect.isclass(obj):
        try:
            obj = obj()
        except Exception as error:
            raise ConfigError(
                f"{what} is a class that cannot be made without arguments "
                f"({type(error).__name__}: {error}); name an instance, or give the class "
                f"defaults"
            ) from None
    missing = [name for name in ("api_version", "run") if not hasattr(obj, name)]
    if missing:
        raise ConfigError(
            f"{what} is not an arm kind: it has no {' and no '.join(missing)} (an arm kind has "
            f"api_version = {ARM_API_VERSION} and run(request) -> ArmResult, optionally "
            f"validate(params, where, task) and cost(params); see docs/arms.md), got "
            f"{type(obj).__name__} {obj!r:.80}"
        )
    version = obj.api_version
    if isinstance(version, bool) or version != ARM_API_VERSION:
        raise ConfigError(
            f"{what} states api_version={version!r}; this neorl-torch runs arm kinds of "
            f"api_version {ARM_API_VERSION}"
        )
    if not callable(obj.run) or not _accepts(obj.run, None):
        raise ConfigError(
            f"{what}: run must be callable as run(request) with one ChunkRequest, got "
            f"{_signature(obj.run)}"
        )
    validate = getattr(obj, "validate", None)
    if validate is not None and (not callable(validate) or not _accepts(validate, {}, "", "")):
        raise ConfigError(
            f"{what}: validate must be callable as validate(params, where, task), got "
            f"{_signature(validate)}"
        )
    cost = getattr(obj, "cost", None)
    if cost is not None and (not callable(cost) or not _accepts(cost, {})):
        raise ConfigError(
            f"{what}: cost must be callable as cost(params) -> ChunkCost, got {_signature(cost)}"
        )
    return obj


def _signature(function: Any) -> str:
    if not callable(function):
        return f"a {type(function).__name__} (not callable)"
    try:
        return f"{getattr(function, '__name__', 'it')}{inspect.signature(function)}"
    except (TypeError, ValueError):
        return repr(function)


def kind_cost(kind: Any, params: dict[str, Any], where: str) -> ChunkCost:
    """An outside kind's :class:`ChunkCost` (its ``cost``, or :data:`DEFAULT_CHUNK_COST`)."""
    cost = getattr(kind, "cost", None)
    if cost is None:
        return DEFAULT_CHUNK_COST
    value = cost(params)
    if not isinstance(value, ChunkCost):
        raise ConfigError(
            f"{where}: cost(params) must return a ChunkCost, got {type(value).__name__} {value!r}"
        )
    numbers = (value.fixed, value.per_run)
    if any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
           or x < 0 for x in numbers) or isinstance(value.max_runs, bool) \
            or not isinstance(value.max_runs, int) or value.max_runs < 1:
        raise ConfigError(
            f"{where}: cost(params) must return a ChunkCost with fixed and per_run numbers >= 0 "
            f"and max_runs an integer >= 1, got {value!r}"
        )
    return value
