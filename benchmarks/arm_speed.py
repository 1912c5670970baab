"""Agent-steps/s of each learning arm per worker, interleaved in one process; PPO's phase profile.

    python benchmarks/arm_speed.py                      # the learning arms of the headline study
    python benchmarks/arm_speed.py --runs 20 --minutes 1 --repeats 3 --profile "PPO NRES"

Each arm is the arm of that name in ``--config`` (default ``configs/neorl-vs-deep-rl.yaml``, so
its params are the study's), run as one chunk of ``--runs`` runs x ``--minutes`` game minutes
with ``run_chunk`` (what a study worker calls), one torch thread. Every arm first runs a short
warm-up chunk (imports, compiled kernels); then ``--repeats`` rounds run every arm once, each
round in a rotated order, so that a change of the machine's load falls on every arm alike.

An agent-step is one game step of one run. The rate is timed between the chunk's progress
reports at ``--skip`` of its game time and at its end (DQN acts without learning for its first
``learning_starts`` game steps; PPO's first update comes after one rollout), in CPU seconds of
this process (what other jobs on a shared machine take is left out) and in wall seconds. The
table gives each arm's median over the rounds and its ratio to the first arm.

``--profile ARM`` (a PPO arm) then runs one more chunk of that arm with timers around the
phases of ``baselines/ppo.py``'s loop, in CPU seconds (inclusive figures; "the rest" of a phase
is its own code: TensorDict indexing and the minibatch's advantage standardisation in the
update, the rollout's ``decisions`` in ``observe``):

- the collector: the policy through ``ActionRepeat`` (networks, action draws) and the rest of
  the collector's batch (the env's step, TensorDict plumbing);
- the learner's ``observe`` (the rollout's transitions) and ``update``: GAE, then per gradient
  step ``ClipPPOLoss``'s forward, the backward pass, the per-run gradient clip, Adam's step;
- the Recorder (bins, progress, logs).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from neorl_torch.threads import single_thread_libraries

# First: numba reads its pool size when it is imported (benchmarks/chunk_costs.py says why). A
# process that has numba already (a test importing this file) keeps its pool and environment:
# numba re-reads the variables at each compilation and refuses a size its started pool lacks.
if "numba" not in sys.modules:
    single_thread_libraries()

from neorl_torch.train.chunks import ChunkRequest

DEFAULT_ARMS = "PPO vector,PPO NRES,DQN vector,DQN NRES,DQN NRES tuned,linear Q NRES"


def arm_requests(config: str, names: list[str], runs: int, minutes: float) -> dict[str, Any]:
    """The chunk request of each named arm of ``config``: ``runs`` runs x ``minutes``."""
    from neorl_torch.studies.spec import load_study

    study = load_study(config)
    arms = {arm.name: arm for arm in study.arms}
    missing = [name for name in names if name not in arms]
    if missing:
        raise SystemExit(f"--arms: {missing} not in {config}; it has {sorted(arms)}")
    return {name: ChunkRequest(arm=name, kind=arms[name].kind, params=arms[name].params,
                               run_ids=list(range(runs)), seed=study.arm_seed(arms[name]),
                               minutes=minutes, world=study.world(), task=study.task, threads=1)
            for name in names}


def timed_chunk(request: ChunkRequest, skip: float) -> dict[str, float]:
    """Run the chunk; its agent-steps per CPU second and per wall second after ``skip``.

    ``skip`` is a fraction of the chunk's game minutes: the clocks are read at the first
    progress report at or after it and at the chunk's end.
    """
    from neorl_torch.studies.arms import run_chunk

    marks: list[tuple[float, float, float]] = []  # (minutes done, cpu, wall)

    def progress(minutes_done: float) -> None:
        if not marks and minutes_done >= skip * request.minutes:
            marks.append((minutes_done, time.process_time(), time.perf_counter()))

    run_chunk(ChunkRequest(**{**request.__dict__, "progress": progress}))
    cpu, wall = time.process_time(), time.perf_counter()
    start, cpu0, wall0 = marks[0]
    steps = len(request.run_ids) * (request.minutes - start) * 60 * request.world.steps_per_second
    return {"cpu_rate": steps / (cpu - cpu0), "wall_rate": steps / (wall - wall0)}


def compare(requests: dict[str, Any], repeats: int, skip: float) -> dict[str, list[dict]]:
    """Every arm once per round, each round in a rotated order (after a warm-up chunk each)."""
    from neorl_torch.studies.arms import run_chunk

    names = list(requests)
    for name in names:
        request = requests[name]
        run_chunk(ChunkRequest(**{**request.__dict__, "run_ids": request.run_ids[:2],
                                  "minutes": 0.05}))
    results: dict[str, list[dict]] = {name: [] for name in names}
    for round_ in range(repeats):
        order = names[round_ % len(names):] + names[:round_ % len(names)]
        for name in order:
            results[name].append(timed_chunk(requests[name], skip))
            rate = results[name][-1]
            print(f"round {round_ + 1} {name:<16} {rate['cpu_rate']:9,.0f} agent-steps per "
                  f"CPU s, {rate['wall_rate']:9,.0f} per wall s", flush=True)
    return results


class PhaseTimers:
    """Inclusive CPU seconds and calls of named phases, by wrapping functions in place."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._undo: list[Callable[[], None]] = []

    def wrap(self, owner: Any, attribute: str, phase: str) -> None:
        """Time every call of ``owner.attribute`` (a class's method or a module's function)."""
        original = getattr(owner, attribute)

        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds[phase] = self.seconds.get(phase, 0.0) + time.process_time() - start
                self.calls[phase] = self.calls.get(phase, 0) + 1

        setattr(owner, attribute, timed)
        self._undo.append(lambda: setattr(owner, attribute, original))

    def restore(self) -> None:
        """Put every wrapped function back."""
        while self._undo:
            self._undo.pop()()

    def get(self, phase: str) -> float:
        return self.seconds.get(phase, 0.0)


@contextmanager
def ppo_phase_timers() -> Iterator[PhaseTimers]:
    """Timers around the phases of ``baselines/ppo.py``'s loop (the module's docstring)."""
    import torch
    from torchrl.objectives import ClipPPOLoss

    from neorl_torch.baselines import dqn, ppo
    from neorl_torch.train.recorder import Recorder

    timers = PhaseTimers()
    make_gae = ppo.make_gae

    def timed_gae(*args: Any, **kwargs: Any) -> Any:
        gae = make_gae(*args, **kwargs)
        timers.wrap(gae, "forward", "GAE")  # nn.Module.__call__ looks forward up on the object
        return gae

    ppo.make_gae = timed_gae
    timers._undo.append(lambda: setattr(ppo, "make_gae", make_gae))
    timers.wrap(dqn.ActionRepeat, "forward", "policy")
    timers.wrap(ppo.PPOLearner, "observe", "observe")
    timers.wrap(ppo.PPOLearner, "update", "update")
    timers.wrap(ClipPPOLoss, "forward", "loss forward")
    timers.wrap(torch.Tensor, "backward", "backward")
    timers.wrap(ppo, "clip_grad_norm_per_run", "gradient clip")
    timers.wrap(torch.optim.Adam, "step", "Adam step")
    timers.wrap(Recorder, "record", "Recorder")
    try:
        yield timers
    finally:
        timers.restore()


def profile_ppo(request: ChunkRequest) -> list[tuple[str, float, int]]:
    """One PPO chunk under :func:`ppo_phase_timers`: (phase, CPU seconds, calls) rows."""
    from neorl_torch.baselines import ppo
    from neorl_torch.train.recorder import Recorder

    started: list[float] = []  # CPU clock when the loop starts (Recorder.start): setup before
    original_start = Recorder.start

    def mark_start(self: Any) -> None:
        started.append(time.process_time())
        original_start(self)

    with ppo_phase_timers() as timers:
        Recorder.start = mark_start
        try:
            cpu = time.process_time()
            ppo.run(request)
            total = time.process_time() - cpu
        finally:
            Recorder.start = original_start
    setup = started[0] - cpu
    t = timers.get
    loop = total - setup
    collector = loop - t("observe") - t("Recorder")
    steps = timers.calls.get("loss forward", 0)
    update_rest = (t("update") - t("GAE") - t("loss forward") - t("backward")
                   - t("gradient clip") - t("Adam step"))
    return [
        ("chunk (CPU s)", total, 1),
        ("setup (env, networks, collector)", setup, 1),
        ("collector: policy (networks, draws, ActionRepeat)", t("policy"),
         timers.calls.get("policy", 0)),
        ("collector: the rest (env step, TensorDict plumbing)", collector - t("policy"), 0),
        ("learner.observe: rollout transitions", t("observe") - t("update"),
         timers.calls.get("observe", 0)),
        ("update: GAE", t("GAE"), timers.calls.get("GAE", 0)),
        ("update: ClipPPOLoss forward", t("loss forward"), steps),
        ("update: backward", t("backward"), timers.calls.get("backward", 0)),
        ("update: per-run gradient clip", t("gradient clip"), timers.calls.get("gradient clip", 0)),
        ("update: Adam step", t("Adam step"), timers.calls.get("Adam step", 0)),
        ("update: the rest (minibatch indexing, advantages)", update_rest, 0),
        ("Recorder", t("Recorder"), timers.calls.get("Recorder", 0)),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/neorl-vs-deep-rl.yaml")
    parser.add_argument("--arms", default=DEFAULT_ARMS, help="comma list of arm names")
    parser.add_argument("--runs", type=int, default=20, help="R, runs in each chunk")
    parser.add_argument("--minutes", type=float, default=1.0, help="game minutes of a chunk")
    parser.add_argument("--skip", type=float, default=0.4,
                        help="time from this fraction of the chunk's game minutes on")
    parser.add_argument("--repeats", type=int, default=3, help="rounds over the arms")
    parser.add_argument("--profile", default="", help="a PPO arm to profile by phase after")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    names = [name.strip() for name in args.arms.split(",") if name.strip()]
    requests = arm_requests(args.config, names + ([args.profile] if args.profile else []),
                            args.runs, args.minutes)
    load = os.getloadavg()[0]
    results = compare({name: requests[name] for name in names}, args.repeats, args.skip)
    first = statistics.median(r["cpu_rate"] for r in results[names[0]])
    print(f"\n{Path(args.config).stem}: R = {args.runs}, {args.minutes:g} game min a chunk, timed "
          f"from {args.skip:g} of it, {args.repeats} rounds, one thread; load average "
          f"{load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end")
    print(f"| arm | agent-steps per CPU s | per wall s | CPU rate / {names[0]}'s |")
    print("|---|---:|---:|---:|")
    for name in names:
        cpu = statistics.median(r["cpu_rate"] for r in results[name])
        wall = statistics.median(r["wall_rate"] for r in results[name])
        print(f"| {name} | {cpu:,.0f} | {wall:,.0f} | {cpu / first:.2f} |")
    if args.profile:
        rows = profile_ppo(requests[args.profile])
        total = rows[0][1]
        print(f"\n{args.profile}: R = {args.runs}, {args.minutes:g} game min, one chunk with "
              f"timers (CPU s, inclusive of nothing below a row)")
        print("| phase | CPU s | share | calls |")
        print("|---|---:|---:|---:|")
        for phase, seconds, calls in rows:
            print(f"| {phase} | {seconds:.2f} | {seconds / total:.0%} | {calls or ''} |")


if __name__ == "__main__":
    main()
