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

from neorl_torch.baselines import dqn, linear_q, ppo, scripted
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
    "ppo": ArmKind(ppo.run, ppo.validate_ppo),
    "random": ArmKind(scripted.run_random, scripted.validate_random),
    "chase": ArmKind(scripted.run_chase, scripted.validate_chase),
}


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


#: kind -> its chunk cost, fitted to one-thread chunks of 25, 50 and 100 runs x 1 game minute on
#: a quiet 2-core machine (``python benchmarks/chunk_costs.py configs/neorl-vs-dqn.yaml --fit
#: 25,50,100``); the water-maze kinds from the agent-steps/s per worker of their 10-run chunks in
#: configs/latent-watermaze.yaml (neoRL latent 2,076, DQN pixels 649; 3,000 steps a minute).
#: neorl (PC+OVC, per-map: ``--fit 25,50,100 --minutes 4 --arms "neoRL PC+OVC"``, load 2.6),
#: linear-q, random and chase since their lean loops: the mean of two fits of 4-minute chunks
#: (``--fit 25,50,100 --minutes 4 --arms "linear Q NRES,random,chase"``, load average 1.3-1.4).
#: DQN (vector, nres): fitted to one-thread chunks of 10, 25 and 50 runs x 6 game minutes
#: (``--fit 10,25,50 --minutes 6 --arms "DQN NRES,DQN vector"``, with MKL's sgemm); learning
#: starts at 20 s, and the replay's growth makes long chunks dearer: a chunk of 50 NRES runs x
#: 80 minutes cost 15 % more per game minute than 3-minute fits had said; these 6-minute fits
#: were within 2 % of a chunk of 50 NRES runs x 160 minutes (3,171 s).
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
#: for a kind the table does not know
DEFAULT_CHUNK_COST = ChunkCost(fixed=0.25, per_run=0.015, max_runs=25)


def chunk_cost(kind: str, params: dict[str, Any]) -> ChunkCost:
    """The chunk cost of an arm (kind and params)."""
    if kind in ("dqn", "ppo"):
        kind = f"{kind}-{params.get('observation', 'vector')}"
    elif kind == "neorl" and params.get("modality") == "latent":
        kind = "neorl-latent"
    elif kind == "neorl" and (params.get("agent") or {}).get("velocity_tiles"):
        kind = "neorl-velocity-tiles"
    return CHUNK_COSTS.get(kind, DEFAULT_CHUNK_COST)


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
