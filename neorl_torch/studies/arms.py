"""The arm registry of a comparison study: every learner kind, its runner and its cost.

An arm is a learner kind with its parameters (:mod:`neorl_torch.train.chunks` says what a chunk
of an arm is). A kind follows the protocol of :mod:`neorl_torch.studies.arm_api` (a runner, which
runs a chunk, optionally a validator, which checks an arm's parameters for a task before anything
runs, and a chunk cost); :func:`resolve_kind` finds it by its name: a built-in kind of
:data:`ARM_KINDS`, a name registered under the entry-point group ``neorl_torch.arms`` (where
neorl-torch's ``pyproject.toml`` registers its built-ins too, through :data:`BUILTIN`), or an
import path ``"package.module:object"``. :func:`run_chunk`, :func:`validate_params` and
:func:`chunk_cost` dispatch on it. The registry sits in the top layer and imports the built-in
runners directly: the neoRL arm (:mod:`neorl_torch.studies.neorl_arm`) and the baselines
(:mod:`neorl_torch.baselines`). A new built-in kind is one line of :data:`ARM_KINDS` (and its
entry point in ``pyproject.toml``, which ``tests/studies/test_plugins.py`` asks for).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import Any

from neorl_torch.baselines import dqn, linear_q, ppo, scripted
from neorl_torch.config import ConfigError
from neorl_torch.studies import neorl_arm
from neorl_torch.studies.arm_api import (
    DEFAULT_CHUNK_COST,
    ENTRY_POINT_GROUP,
    ArmKind,
    ChunkCost,
    check_arm_kind,
    kind_cost,
    load_object,
)
from neorl_torch.threads import use_threads
from neorl_torch.train.chunks import ArmResult, ChunkRequest

__all__ = ["ARM_KINDS", "BUILTIN", "CHUNK_COSTS", "ArmKind", "ChunkCost", "chunk_cost",
           "resolve_kind", "run_chunk", "runner", "validate_params"]


#: kind -> its runner and parameter check.
ARM_KINDS: dict[str, ArmKind] = {
    "neorl": ArmKind(neorl_arm.run_neorl, neorl_arm.validate_neorl),
    "dqn": ArmKind(dqn.run, dqn.validate_dqn),
    "linear-q": ArmKind(linear_q.run, linear_q.validate_linear_q),
    "ppo": ArmKind(ppo.run, ppo.validate_ppo),
    "random": ArmKind(scripted.run_random, scripted.validate_random),
    "chase": ArmKind(scripted.run_chase, scripted.validate_chase),
}


#: kind -> its chunk cost, fitted to one-thread chunks on a quiet 2-core machine
#: (``python benchmarks/chunk_costs.py CONFIG --fit ...``; each kind's fit: docs/baselines.md).
CHUNK_COSTS: dict[str, ChunkCost] = {
    "neorl": ChunkCost(fixed=0.25, per_run=0.015, max_runs=50),
    "neorl-latent": ChunkCost(fixed=0.0, per_run=1.45, max_runs=25),
    # the conjunctive velocity blocks: 38.5 MB of weights per run (configs/neorl-recommended)
    "neorl-velocity-tiles": ChunkCost(fixed=0.68, per_run=0.046, max_runs=25),
    "linear-q": ChunkCost(fixed=0.17, per_run=0.0027, max_runs=100),
    # the gradient steps run by run (dqn_step), so many runs a chunk cost no cache; a chunk of
    # 50 NRES runs holds about 1 GB at 160 game minutes (its replay: 96,000 decisions a run)
    "dqn-vector": ChunkCost(fixed=1.00, per_run=0.146, max_runs=50),
    "dqn-nres": ChunkCost(fixed=1.53, per_run=0.375, max_runs=50),
    "dqn-pixels": ChunkCost(fixed=0.0, per_run=4.6, max_runs=25),
    # PPO (the Collector loop; acting and the env step are most of it, docs/ppo.md): one-thread
    # chunks of 5 and 20 runs x 1 game minute on a 2-core machine under a load of about 15,
    # scaled by DQN's chunks of 20 runs x 1 minute run between them (11.5 s vector, 21.4 s nres
    # against 3.9 s and 9.0 s above); pixels from a chunk of 4 runs (43.7 s, beside a DQN
    # vector chunk of 20 that took 10.6 s: load factor 2.7)
    "ppo-vector": ChunkCost(fixed=3.6, per_run=0.018, max_runs=50),
    "ppo-nres": ChunkCost(fixed=5.1, per_run=0.27, max_runs=50),
    "ppo-pixels": ChunkCost(fixed=0.0, per_run=4.0, max_runs=25),
    "random": ChunkCost(fixed=0.071, per_run=0.00044, max_runs=100),
    "chase": ChunkCost(fixed=0.11, per_run=0.0024, max_runs=100),
}


class _BuiltIn:
    """:data:`ARM_KINDS` by attribute (``linear_q`` for ``linear-q``).

    The built-in kinds' entry points in ``pyproject.toml`` name them by it:
    ``neorl_torch.studies.arms:BUILTIN.<kind>``.
    """

    def __getattr__(self, name: str) -> ArmKind:
        kind = name.replace("_", "-")
        if kind not in ARM_KINDS:
            raise AttributeError(f"no built-in arm kind {kind!r}")
        return ARM_KINDS[kind]


#: The built-in kinds as the package's own entry points load them.
BUILTIN = _BuiltIn()


@functools.lru_cache(maxsize=1)
def _entry_point_table() -> dict[str, list[Any]]:
    """Name -> the entry points of group ``neorl_torch.arms`` (every installed dist), read once."""
    table: dict[str, list[Any]] = {}
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        if all(entry.value != known.value for known in table.get(entry.name, [])):
            table.setdefault(entry.name, []).append(entry)  # one dist seen twice counts once
    return table


#: Outside kinds already loaded and checked in this process: kind -> the kind object.
_LOADED: dict[str, Any] = {}


def clear_kind_cache() -> None:
    """Forget the entry points read and the kinds loaded (after installing a package)."""
    _entry_point_table.cache_clear()
    _LOADED.clear()


def registered_names() -> list[str]:
    """Every kind name: the built-ins and the names installed packages register."""
    return sorted(set(ARM_KINDS) | set(_entry_point_table()))


def _load_kind(kind: str, where: str) -> Any:
    if ":" in kind:
        return check_arm_kind(load_object(kind, where), where, f"kind {kind!r} (import path)")
    found = _entry_point_table().get(kind, [])
    if len(found) > 1:
        owners = sorted(f"{getattr(entry.dist, 'name', '?')} ({entry.value})" for entry in found)
        raise ConfigError(
            f"{where}: kind {kind!r} is registered by more than one package under entry-point "
            f"group {ENTRY_POINT_GROUP!r}: {', '.join(owners)}; uninstall one, or name the kind "
            f"by its import path"
        )
    if found:
        source = f"kind {kind!r} (entry point {found[0].value!r})"
        return check_arm_kind(load_object(found[0].value, f"{where}: {source}"), where, source)
    return None


def _unknown(kind: Any, where: str) -> str:
    return (f"{where}: kind must be one of {registered_names()} (built in, or registered under "
            f"entry-point group {ENTRY_POINT_GROUP!r}) or an import path "
            f"'package.module:object' (docs/arms.md), got {kind!r}")


def resolve_kind(kind: Any, where: str = "arm") -> Any:
    """The arm kind a config's ``kind`` names (see the module), checked against the protocol.

    An entry point of that name wins over :data:`ARM_KINDS` (the built-ins are entry points of
    the installed package, loading the same objects); :data:`ARM_KINDS` serves a source tree
    whose package metadata is not installed. An outside kind is loaded once per process.

    Raises:
        ConfigError: naming ``where``, the kind and what is missing (an unknown name, a module
            that does not import, an object that does not fit
            :func:`~neorl_torch.studies.arm_api.check_arm_kind`).
    """
    if not isinstance(kind, str) or not kind:
        raise ConfigError(_unknown(kind, where))
    if kind not in _LOADED:
        loaded = _load_kind(kind, where)
        if loaded is None:
            if kind in ARM_KINDS:
                return ARM_KINDS[kind]
            raise ConfigError(_unknown(kind, where))
        _LOADED[kind] = loaded
    return _LOADED[kind]


def chunk_cost(kind: str, params: dict[str, Any]) -> ChunkCost:
    """The chunk cost of an arm (kind and params)."""
    if kind not in ARM_KINDS and kind not in CHUNK_COSTS:
        try:
            outside = resolve_kind(kind)
        except ConfigError:  # a kind that does not load is refused by the study's check
            return DEFAULT_CHUNK_COST
        return kind_cost(outside, params, f"kind {kind!r}")  # its own cost, or the default
    if kind in ARM_KINDS and ARM_KINDS[kind].cost is not None:
        return ARM_KINDS[kind].cost(params)
    if kind in ("dqn", "ppo"):
        kind = f"{kind}-{params.get('observation', 'vector')}"
    elif kind == "neorl" and params.get("modality") == "latent":
        kind = "neorl-latent"
    elif kind == "neorl" and (params.get("agent") or {}).get("velocity_tiles"):
        kind = "neorl-velocity-tiles"
    return CHUNK_COSTS.get(kind, DEFAULT_CHUNK_COST)


def runner(kind: str) -> Callable[[ChunkRequest], ArmResult]:
    """The runner function of an arm kind."""
    return resolve_kind(kind).run


def validate_params(
    kind: str, params: dict[str, Any], where: str, task: str = "waterworld"
) -> None:
    """Check an arm's parameters for a task without running it.

    The kind's ``validate`` (if it has one) raises :class:`~neorl_torch.config.ConfigError`
    naming the bad key, or the task the kind cannot run on, so a study is refused before any of
    its runs start.
    """
    arm = where.removesuffix(" params")
    found = resolve_kind(kind, arm)
    check = getattr(found, "validate", None)
    if check is not None:
        check(params, where, task)
    if kind not in ARM_KINDS:  # an outside kind's cost must be a ChunkCost too, checked now
        kind_cost(found, params, f"{arm}: kind {kind!r}")


def run_chunk(request: ChunkRequest) -> ArmResult:
    """Run one chunk of an arm, on ``request.threads`` threads (the one place a study sets them).

    What ran its reference instead of its compiled twin, and why, goes to the result's
    ``reference_code`` (the study's summary.md lists it).
    """
    from neorl_torch.compiled import recording_fallbacks

    use_threads(request.threads)
    with recording_fallbacks() as noted:
        result = runner(request.kind)(request)
    result.reference_code = [f"{component}: {reason}" for component, reason in noted]
    return result
