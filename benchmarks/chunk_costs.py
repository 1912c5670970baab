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
                        help="runs per paper-scale chunk; a comma list gives one table each")
    parser.add_argument("--paper-runs", type=int, default=100)
    parser.add_argument("--paper-minutes", type=float, default=160.0)
    parser.add_argument("--cpus", type=int, default=2, help="CPUs per machine")
    parser.add_argument("--machines", default="1,2,4,8,16,32")
    parser.add_argument("--start", type=float, default=0.0, help="s once per study (Ray start)")
    parser.add_argument("--overhead", type=float, default=0.0, help="s per chunk (backend)")
    parser.add_argument("--arms", default=None,
                        help="comma list of arm names: measure only these (default: all)")
    args = parser.parse_args()

    import tempfile

    from neorl_torch.studies.arms import run_chunk
    from neorl_torch.studies.runner import longest_first_makespan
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
        studies.append((Path(path).stem, keys))
    if args.fit:
        return
    machines = [int(m) for m in args.machines.split(",")]
    scale = args.paper_minutes / args.minutes
    for chunk_runs in (int(c) for c in args.chunk_runs.split(",")):
        per_arm = math.ceil(args.paper_runs / chunk_runs)
        print(f"\npaper scale: {args.paper_runs} runs x {args.paper_minutes:g} game min per arm, "
              f"chunks of {chunk_runs} runs; machines of {args.cpus} CPUs; estimates")
        print("| study | chunks | CPU hours | " + " | ".join(
            f"{n} machine{'s' * (n > 1)}" for n in machines) + " |")
        print("|---|---:|---:|" + "---:|" * len(machines))
        for name, keys in studies:
            chunks = [cost[k] * scale * chunk_runs / args.runs + args.overhead
                      for k in keys for _ in range(per_arm)]
            cells = []
            for n in machines:
                seconds = longest_first_makespan(chunks, n * args.cpus) + args.start
                hours = seconds >= 3600
                cells.append(f"{seconds / 3600:.1f} h" if hours else f"{seconds / 60:.0f} min")
            print(f"| {name} | {len(chunks)} | {sum(chunks) / 3600:.1f} | " + " | ".join(cells)
                  + " |")

if __name__ == "__main__":
    main()
