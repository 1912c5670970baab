"""The arm registry of a comparison study: every learner kind, its runner and its cost.

An arm is a learner kind with its parameters (:mod:`neorl_torch.train.chunks` says what a chunk
of an arm is). Each kind has a runner, which runs a chunk, and optionally a validator, which
checks an arm's parameters for a task before anything runs; :func:`run_chunk` and
:func:`validate_params` dispatch on the kind. The registry sits in the top layer and imports the
runners directly: the neoRL arm (:mod:`neorl_torch.studies.neorl_arm`) and the baselines
(:mod:`neorl_torch.baselines`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from neorl_torch.baselines import dqn, linear_q, scripted
from neorl_torch.studies import neorl_arm
from neorl_torch.train.chunks import ArmResult, ChunkRequest


@dataclass(frozen=True)
class ArmKind:
    """A learner kind: its runner and, optionally, the check of its parameters.

    Attributes:
        run (callable): ``run(request) -> ArmResult`` runs a chunk.
        validate (callable, optional): ``validate(params, where, task)`` raises
            :class:`~neorl_torch.config.ConfigError` naming a bad key, or the task the kind
            cannot run on, so a study is refused before any of its runs start.
    """

    run: Callable[[ChunkRequest], ArmResult]
    validate: Callable[[dict[str, Any], str, str], Any] | None = None


#: kind -> its runner and parameter check.
ARM_KINDS: dict[str, ArmKind] = {
    "neorl": ArmKind(neorl_arm.run_neorl, neorl_arm.validate_neorl),
    "dqn": ArmKind(dqn.run, dqn.validate_dqn),
    "linear-q": ArmKind(linear_q.run, linear_q.validate_linear_q),
    "random": ArmKind(scripted.run_random, scripted.validate_random),
    "chase": ArmKind(scripted.run_chase, scripted.validate_chase),
}


#: Wall time per run and game minute of each kind, relative to neoRL PC+OVC on WaterWorld: the
#: inverse of the agent-steps/s measured per worker with 20-run chunks (neorl-vs-dqn: neoRL
#: 14,170, linear Q 16,130, DQN vector 6,103, DQN NRES 2,124, random 44,263, chase 31,144;
#: latent-watermaze, 10-run chunks: neoRL latent 2,076, neoRL PC 4,226, DQN pixels 649). The
#: study runner starts the costliest chunks first so that no long chunk starts last.
RELATIVE_COST: dict[str, float] = {
    "neorl": 1.0, "neorl-latent": 7.0, "linear-q": 0.9, "dqn-vector": 2.3, "dqn-nres": 6.7,
    "dqn-pixels": 22.0, "random": 0.3, "chase": 0.45,
}


def relative_cost(kind: str, params: dict[str, Any]) -> float:
    """Estimated wall time per run and game minute of an arm (neoRL PC+OVC = 1; 1 if unknown)."""
    if kind == "dqn":
        kind = f"dqn-{params.get('observation', 'vector')}"
    elif kind == "neorl" and params.get("modality") == "latent":
        kind = "neorl-latent"
    return RELATIVE_COST.get(kind, 1.0)


def runner(kind: str) -> Callable[[ChunkRequest], ArmResult]:
    """The runner function of an arm kind."""
    if kind not in ARM_KINDS:
        raise ValueError(f"arm kind must be one of {sorted(ARM_KINDS)}, got kind={kind!r}")
    return ARM_KINDS[kind].run


def validate_params(
    kind: str, params: dict[str, Any], where: str, task: str = "waterworld"
) -> None:
    """Check an arm's parameters for a task without running it.

    The kind's ``validate`` (if it has one) raises :class:`~neorl_torch.config.ConfigError`
    naming the bad key, or the task the kind cannot run on, so a study is refused before any of
    its runs start.
    """
    if kind not in ARM_KINDS:
        raise ValueError(f"{where}.kind must be one of {sorted(ARM_KINDS)}, got kind={kind!r}")
    check = ARM_KINDS[kind].validate
    if check is not None:
        check(params, where, task)


def run_chunk(request: ChunkRequest) -> ArmResult:
    """Run one chunk of an arm."""
    return runner(request.kind)(request)
