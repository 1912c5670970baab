"""Per-chunk cost of each arm of some studies; what their paper-scale runs would take on N machines.

For every distinct arm (kind and params) of the configs, runs one chunk of ``--runs`` runs x
``--minutes`` game minutes in this process (one thread, after a short warm-up chunk that pays for
imports and compiled kernels) and measures its CPU time, which holds up on a busy machine better
than wall time. A chunk's cost grows with its game minutes, so the
cost of a paper-scale chunk (``--chunk-runs`` runs x ``--paper-minutes``) is the measured cost
scaled by game minutes. Then, per study at paper scale (``--paper-runs`` runs per arm), the
longest-first schedule of its chunks on N machines of ``--cpus`` CPUs gives an estimate of its
wall time, adding ``--start`` seconds once (Ray's start) and ``--overhead`` seconds per chunk.

    python benchmarks/chunk_costs.py configs/compositionality.yaml configs/generality.yaml \
        configs/neorl-vs-dqn.yaml configs/paper-scale-pc-ovc.yaml --runs 25 --minutes 1

These are estimates from short chunks, not measured paper-scale runs.

``--model`` measures nothing: each chunk's CPU time is the study runner's own estimate, the arm
kind's ``ChunkCost`` (``neorl_torch.studies.arms.chunk_cost``: ``fixed + runs * per_run`` CPU s
per game minute, fitted on a quiet machine), at the paper's chunk size capped by the kind's
``max_runs`` (an ``sb3`` chunk holds at most 5 runs); it takes seconds, and on a loaded machine
it is the figure to trust over a short measured chunk, whose CPU time a load inflates.

``--fit 25,50,100`` measures each arm at each of these chunk sizes instead and prints the
least-squares fit ``fixed + runs * per_run`` of its CPU seconds per game minute: the figures of
``neorl_torch.studies.arms.CHUNK_COSTS``, from which the study runner sizes chunks.
"""

import argparse
import json
import math
import time
from pathlib import Path

from neorl_torch.threads import single_thread_libraries

# First: numba reads its pool size when it is imported, and a kernel compiled after the pool has
# started with another size raises RuntimeError (a neoRL arm and then a DQN arm in one process).
single_thread_libraries()

from neorl_torch.train.chunks import ChunkRequest  # noqa: E402  (imports the envs, and numba)


def fit_chunk_cost(request, sizes: list[int], label: str) -> float:
    """CPU seconds per game minute of the request's arm at each chunk size, and their fit.

    Prints each measurement and the least-squares ``fixed + runs * per_run`` (CPU s per game
    minute); returns ``per_run``.
    """
    import numpy as np

    from neorl_torch.studies.arms import run_chunk

    per_minute = []
    # a short chunk at the first size first: compiled kernels specialise on the shapes
    run_chunk(ChunkRequest(**{**request.__dict__, "run_ids": list(range(sizes[0])),
                              "minutes": min(request.minutes, 0.1)}))
    for runs in sizes:
        cpu = time.process_time()
        run_chunk(ChunkRequest(**{**request.__dict__, "run_ids": list(range(runs))}))
        per_minute.append((time.process_time() - cpu) / request.minutes)
        print(f"{label} {runs:4d} runs: {per_minute[-1]:7.2f} CPU s per game minute", flush=True)
    per_run, fixed = np.polyfit(np.array(sizes, float), np.array(per_minute), 1)
    print(f"{label} fit: ChunkCost(fixed={fixed:.3g}, per_run={per_run:.3g})", flush=True)
    return float(per_run)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("configs", nargs="+")
    parser.add_argument("--runs", type=int, default=25, help="runs of the measured chunk")
    parser.add_argument("--minutes", type=float, default=1.0, help="its game minutes")
    parser.add_argument("--fit", help="comma-separated chunk sizes: fit fixed + runs * per_run")
    parser.add_argument("--chunk-runs", default="25",
                        help="runs per paper-scale chunk; a comma list gives one table each; "
                             "with --model, 'plan' sizes each arm's chunks as the runner does "
                             "for the cluster's CPUs")
    parser.add_argument("--paper-runs", type=int, default=100)
    parser.add_argument("--paper-minutes", type=float, default=160.0)
    parser.add_argument("--cpus", type=int, default=2, help="CPUs per machine")
    parser.add_argument("--machines", default="1,2,4,8,16,32")
    parser.add_argument("--start", type=float, default=0.0, help="s once per study (Ray start)")
    parser.add_argument("--overhead", type=float, default=0.0, help="s per chunk (backend)")
    parser.add_argument("--model", action="store_true",
                        help="no measurement: the arm kinds' ChunkCost (the runner's estimate)")
    parser.add_argument("--config-chunk-runs", type=int, default=None,
                        help="with --chunk-runs plan: this chunk_runs in place of each config's "
                             "(0: the runner sizes the chunks, as for a config without it)")
    parser.add_argument("--arms", default=None,
                        help="comma list of arm names: measure only these (default: all)")
    args = parser.parse_args()

    import tempfile

    from neorl_torch.studies.arms import chunk_cost, run_chunk
    from neorl_torch.studies.runner import CHUNK_START_SECONDS, longest_first_makespan
    from neorl_torch.studies.spec import load_study

    tb_root = Path(tempfile.mkdtemp(prefix="chunk-costs-"))
    cost: dict[str, float] = {}
    studies = []
    for path in args.configs:
        study = load_study(path)
        keys = []
        chosen = None if args.arms is None else args.arms.split(",")
        for arm in study.arms:
            if chosen is not None and arm.name not in chosen:
                continue
            key = json.dumps([arm.kind, arm.params], sort_keys=True)
            keys.append(key)
            if key in cost:
                continue
            if args.model:
                cost[key] = chunk_cost(arm.kind, arm.params)
                print(f"{Path(path).stem:20s} {arm.name:28s} model: {cost[key]}", flush=True)
                continue
            request = ChunkRequest(
                arm=arm.name, kind=arm.kind, params=arm.params,
                run_ids=list(range(args.runs)), seed=study.arm_seed(arm), minutes=args.minutes,
                world=study.world(), task=study.task, threads=1,
                tb_dir=tb_root / f"{len(cost)}",  # TensorBoard logs, as a study writes them
            )
            # warm-up (imports, compiled kernels): one run for a few game seconds
            run_chunk(ChunkRequest(**{**request.__dict__, "run_ids": [0], "minutes": 0.05,
                                      "tb_dir": tb_root / "warm-up" / f"{len(cost)}"}))
            if args.fit:
                cost[key] = fit_chunk_cost(request, [int(r) for r in args.fit.split(",")],
                                           f"{Path(path).stem:20s} {arm.name:28s}")
                continue
            cpu, wall = time.process_time(), time.perf_counter()
            run_chunk(request)
            cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
            cost[key] = cpu
            print(f"{Path(path).stem:20s} {arm.name:28s} {args.runs} runs x {args.minutes:g} "
                  f"min: cpu {cpu:7.2f} s, wall {wall:7.2f} s", flush=True)
        studies.append((Path(path).stem, keys, study))
    if args.fit:
        return
    machines = [int(m) for m in args.machines.split(",")]
    scale = args.paper_minutes / args.minutes
    sizes = args.chunk_runs.split(",")
    if "plan" in sizes:
        if not args.model:
            parser.error("--chunk-runs plan needs --model")
        print_planned(studies, args, machines)
        sizes.remove("plan")
    for chunk_runs in (int(c) for c in sizes):
        per_arm = math.ceil(args.paper_runs / chunk_runs)
        capped = " (or the kind's max_runs)" if args.model else ""
        print(f"\npaper scale: {args.paper_runs} runs x {args.paper_minutes:g} game min per arm, "
              f"chunks of {chunk_runs} runs{capped}; machines of {args.cpus} CPUs; estimates")
        print("| study | chunks | CPU hours | " + " | ".join(
            f"{n} machine{'s' * (n > 1)}" for n in machines) + " |")
        print("|---|---:|---:|" + "---:|" * len(machines))
        for name, keys, _ in studies:
            if args.model:  # the kind's estimate at its chunk size, as the runner plans it
                chunks = []
                for k in keys:
                    size = min(chunk_runs, cost[k].max_runs)
                    sizes = [size] * (args.paper_runs // size) + (
                        [args.paper_runs % size] if args.paper_runs % size else [])
                    chunks += [CHUNK_START_SECONDS + cost[k].seconds(n, args.paper_minutes)
                               + args.overhead for n in sizes]
            else:
                chunks = [cost[k] * scale * chunk_runs / args.runs + args.overhead
                          for k in keys for _ in range(per_arm)]
            cells = []
            for n in machines:
                seconds = longest_first_makespan(chunks, n * args.cpus) + args.start
                hours = seconds >= 3600
                cells.append(f"{seconds / 3600:.1f} h" if hours else f"{seconds / 60:.0f} min")
            print(f"| {name} | {len(chunks)} | {sum(chunks) / 3600:.1f} | " + " | ".join(cells)
                  + " |")

def print_planned(studies: list, args: argparse.Namespace, machines: list[int]) -> None:
    """The paper-scale table with each arm's chunks sized by the runner's own plan.

    For N machines of ``--cpus`` CPUs the runner (and the Ray backend, with the cluster's CPU
    count for the workers) sizes every arm's chunks for the shortest estimated wall time on N x
    cpus workers (:func:`~neorl_torch.studies.runner.plan_chunk_runs`); each chunk's CPU time is
    its kind's ``ChunkCost`` plus the runner's start cost, plus ``--overhead``.
    """
    import dataclasses
    import tempfile

    from neorl_torch.studies.arms import chunk_cost
    from neorl_torch.studies.runner import (
        CHUNK_START_SECONDS,
        longest_first_makespan,
        plan_jobs,
    )

    print(f"\npaper scale: {args.paper_runs} runs x {args.paper_minutes:g} game min per arm, "
          f"chunks sized by the runner's plan for each cluster (or the config's chunk_runs"
          f"{'' if args.config_chunk_runs is None else f', here {args.config_chunk_runs}'}); "
          f"machines of {args.cpus} CPUs; estimates from the arm kinds' ChunkCost")
    print("| study | CPU hours (1 machine's plan) | " + " | ".join(
        f"{n} machine{'s' * (n > 1)}" for n in machines) + " |")
    print("|---|---:|" + "---:|" * len(machines))
    out = Path(tempfile.mkdtemp(prefix="chunk-plan-"))
    for name, _, study in studies:
        chunk_runs = study.chunk_runs if args.config_chunk_runs is None else args.config_chunk_runs
        paper = dataclasses.replace(
            study, runs=args.paper_runs, minutes=args.paper_minutes, chunk_runs=chunk_runs,
            arms=[dataclasses.replace(arm, runs=args.paper_runs, minutes=args.paper_minutes)
                  for arm in study.arms])
        cells, cpu_hours = [], None
        for n in machines:
            jobs, _ = plan_jobs(paper, out / name, n * args.cpus)
            chunks = [CHUNK_START_SECONDS + chunk_cost(job.arm.kind, job.arm.params).seconds(
                len(job.run_ids), job.request.minutes) + args.overhead for job in jobs]
            cpu_hours = sum(chunks) / 3600 if cpu_hours is None else cpu_hours
            seconds = longest_first_makespan(chunks, n * args.cpus) + args.start
            cells.append(f"{seconds / 3600:.1f} h" if seconds >= 3600 else
                         f"{seconds / 60:.0f} min")
        print(f"| {name} | {cpu_hours:.1f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
