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
"""

import argparse
import heapq
import json
import math
import time
from pathlib import Path

from neorl_torch.threads import single_thread_libraries

single_thread_libraries()


def schedule(costs: list[float], workers: int) -> float:
    """Makespan of the chunks started longest first on ``workers`` CPUs."""
    finish = [0.0] * workers
    for cost in sorted(costs, reverse=True):
        heapq.heappush(finish, heapq.heappop(finish) + cost)
    return max(finish)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("configs", nargs="+")
    parser.add_argument("--runs", type=int, default=25, help="runs of the measured chunk")
    parser.add_argument("--minutes", type=float, default=1.0, help="its game minutes")
    parser.add_argument("--chunk-runs", default="25",
                        help="runs per paper-scale chunk; a comma list gives one table each")
    parser.add_argument("--paper-runs", type=int, default=100)
    parser.add_argument("--paper-minutes", type=float, default=160.0)
    parser.add_argument("--cpus", type=int, default=2, help="CPUs per machine")
    parser.add_argument("--machines", default="1,2,4,8,16,32")
    parser.add_argument("--start", type=float, default=0.0, help="s once per study (Ray start)")
    parser.add_argument("--overhead", type=float, default=0.0, help="s per chunk (backend)")
    args = parser.parse_args()

    import tempfile

    from neorl_torch.studies.arms import run_chunk
    from neorl_torch.studies.spec import load_study
    from neorl_torch.train.chunks import ChunkRequest

    tb_root = Path(tempfile.mkdtemp(prefix="chunk-costs-"))
    cost: dict[str, float] = {}
    studies = []
    for path in args.configs:
        study = load_study(path)
        keys = []
        for arm in study.arms:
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
            cpu, wall = time.process_time(), time.perf_counter()
            run_chunk(request)
            cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
            cost[key] = cpu
            print(f"{Path(path).stem:20s} {arm.name:28s} {args.runs} runs x {args.minutes:g} "
                  f"min: cpu {cpu:6.1f} s, wall {wall:6.1f} s", flush=True)
        studies.append((Path(path).stem, keys))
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
                seconds = schedule(chunks, n * args.cpus) + args.start
                hours = seconds >= 3600
                cells.append(f"{seconds / 3600:.1f} h" if hours else f"{seconds / 60:.0f} min")
            print(f"| {name} | {len(chunks)} | {sum(chunks) / 3600:.1f} | " + " | ".join(cells)
                  + " |")

if __name__ == "__main__":
    main()
