"""Before/after in one run: agent-steps/s of two source trees, measured interleaved.

On a shared machine absolute rates drift from minute to minute, so a speed-up is only worth the
ratio of two measurements taken side by side, and on a machine whose cores other jobs share, the
agent-steps per CPU-second of a process is the steadier figure. This script trains neoRL PC+OVC
agents (as ``bench_agent.py`` does) with the code of two checkouts, alternating which goes first,
several times, and prints each run, the medians and their ratio, with the load average.

    python benchmarks/ab.py --before ../main-old --agents 100 --processes 2 --repeats 3

``--agent-params`` (JSON) sets options of the neoRL agent on both sides, and ``--before-loop`` /
``--after-loop`` pick the trainer's loop (``lean`` or ``collector``), so one tree's two loops can
be compared, e.g. the recommended agent's:

    python benchmarks/ab.py --before . --before-loop collector --agents 25 --processes 1 \
        --agent-params '{"resolutions": [5, 7, 11, 13], "aversion_balance": true,
        "step_size": "count", "gamma": 0.95, "exploration_bonus": 0.1, "velocity_tiles": 5}'

``--before`` and ``--after`` are source trees (folders holding ``neorl_torch/``); each child
process puts its tree first on ``PYTHONPATH`` and sizes the numerical libraries to one thread.

``--dqn`` measures a chunk of the DQN baseline instead (``--agents`` runs in one process per
``--processes``, on the arm's ``params``: ``--before-params`` / ``--after-params``, JSON, e.g.
``'{"observation": "nres"}'``), timed over ``--seconds`` game seconds of learning after a
2-second warm-up from ``learning_starts``, the first-layer options of the two sides compared
in the same tree as well as across trees:

    python benchmarks/ab.py --dqn --before . --after-params '{"observation": "nres",
        "first_layer": "lazy"}' --before-params '{"observation": "nres",
        "first_layer": "exact"}' --agents 20 --processes 1 --seconds 20 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, sys, time
agents, coupling = int(sys.argv[1]), sys.argv[2]
seconds, seed = float(sys.argv[3]), int(sys.argv[4])
options = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
lean = len(sys.argv) <= 6 or sys.argv[6] == "lean"
warmup = float(sys.argv[7]) if len(sys.argv) > 7 else 2.0
import torch
torch.set_num_threads(1)
from neorl_torch.agent.config import AgentConfig
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.trainer import NeoRLTrainer
config = TrainConfig(name="ab", runs=agents, minutes=(seconds + warmup) / 60, seed=seed,
                     agent=AgentConfig(**{"modalities": ["pc", "ovc"], "coupling": coupling,
                                          **options}), threads=1,
                     value_map_every_minutes=0, checkpoint_every_seconds=1e9)
# Only a Collector loop is asked for by name (a tree from before the lean loop knows no lean).
trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False,
                       **({} if lean else {"lean": False}))
marks = {}
def mark(trainer, step):
    if step >= warmup * trainer.steps_per_second and "start" not in marks:
        marks["start"] = (time.perf_counter(), step, time.process_time())
trainer.on_phase = mark
trainer.train(resume=False)
end, cpu_end = time.perf_counter(), time.process_time()
t0, step0, cpu0 = marks["start"]
rss = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmRSS:")][0]
print(json.dumps({"rate": agents * (trainer.step - step0) / (end - t0), "rss_mib": rss / 1024,
                  "cpu_rate": agents * (trainer.step - step0) / (cpu_end - cpu0),
                  "rewards": float(getattr(trainer, "recorder", trainer).binner.bins.sum())}))
"""

CHILD_DQN = r"""
import importlib.util, json, sys, time
from pathlib import Path
tree, runs, seconds = Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
seed, params = int(sys.argv[4]), json.loads(sys.argv[5])
import torch
torch.set_num_threads(1)
import neorl_torch
# An editable install maps neorl_torch.baselines to its own checkout: map it to the tree's.
for name, folder in (("neorl_torch.baselines", "baselines"), ("neorl_torch.configs", "configs")):
    if (tree / folder / "__init__.py").exists() and not (tree / "neorl_torch" / folder).exists():
        spec = importlib.util.spec_from_file_location(
            name, tree / folder / "__init__.py", submodule_search_locations=[str(tree / folder)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
try:
    from neorl_torch.baselines import dqn
except ImportError:  # the layout before the package moves: a top-level baselines package
    from baselines import dqn
from neorl_torch.envs.config import WaterWorldConfig
world = WaterWorldConfig()
T = round(0.2 * world.steps_per_second)
warmup = 2.0
start_batch = round((params.get("learning_starts", 1000) + warmup * world.steps_per_second) / T)
marks = {"batches": 0}
def counted(method):
    def wrapper(self, *args, **kwargs):
        marks["batches"] += 1
        if marks["batches"] == start_batch:
            marks["start"] = (time.perf_counter(), time.process_time())
        return method(self, *args, **kwargs)
    return wrapper
for name in ("record", "record_outcome"):
    if hasattr(dqn.Recorder, name):
        setattr(dqn.Recorder, name, counted(getattr(dqn.Recorder, name)))
minutes = (start_batch * T + seconds * world.steps_per_second) / world.steps_per_second / 60
request = dqn.ChunkRequest(arm="DQN", kind="dqn", params=params, run_ids=list(range(runs)),
                           seed=seed, minutes=minutes, world=world)
result = dqn.run(request)
end, cpu_end = time.perf_counter(), time.process_time()
t0, cpu0 = marks["start"]
steps = (marks["batches"] - start_batch) * T
rss = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmRSS:")][0]
print(json.dumps({"rate": runs * steps / (end - t0), "rss_mib": rss / 1024,
                  "cpu_rate": runs * steps / (cpu_end - cpu0),
                  "rewards": float(result.rewards.sum()), "source": dqn.__file__}))
"""


def run_tree(tree: Path, agents: int, processes: int, coupling: str, seconds: float,
             dqn_params: dict | None = None, agent_params: dict | None = None,
             loop: str = "lean", warmup: float = 2.0) -> dict:
    """Agent-steps/s of ``processes`` concurrent children of ``agents / processes`` runs each.

    With ``dqn_params`` the children run DQN chunks on those arm parameters; otherwise neoRL
    agents with ``agent_params`` on the trainer's ``loop``.
    """
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    if dqn_params is None:
        extra = [json.dumps(agent_params), loop, str(warmup)] \
            if agent_params or loop != "lean" or warmup != 2.0 else []
        commands = [[sys.executable, "-c", CHILD, str(agents // processes), coupling,
                     str(seconds), str(seed), *extra] for seed in range(processes)]
    else:
        commands = [[sys.executable, "-c", CHILD_DQN, str(tree), str(agents // processes),
                     str(seconds), str(seed), json.dumps(dqn_params)] for seed in range(processes)]
    children = [
        subprocess.Popen(
            command,
            # In the tree's folder: ``python -c`` puts the working folder first on sys.path.
            env=env, stdout=subprocess.PIPE, text=True, cwd=tree,
        )
        for command in commands
    ]
    results = [json.loads(child.communicate()[0].strip().splitlines()[-1]) for child in children]
    return {
        "rate": sum(r["rate"] for r in results),
        "cpu_rate": sum(r["cpu_rate"] for r in results) / len(results),
        "rss_mib": sum(r["rss_mib"] for r in results),
        "rewards": sum(r["rewards"] for r in results),
        "source": results[0].get("source"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, type=Path, help="source tree of the baseline")
    parser.add_argument("--after", type=Path, default=Path(__file__).resolve().parents[1],
                        help="source tree measured against it (default: this checkout)")
    parser.add_argument("--agents", type=int, default=100, help="B, runs over all processes")
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--coupling", default="per-map")
    parser.add_argument("--seconds", type=float, default=10.0, help="game seconds measured")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--warmup", type=float, default=2.0,
                        help="neoRL: game seconds learned before the timing starts (the agents' "
                             "state then, e.g. a sparse layer's stored rows, is what is timed)")
    parser.add_argument("--dqn", action="store_true",
                        help="measure DQN chunks (learning phase) instead of neoRL agents")
    parser.add_argument("--before-params", default='{"observation": "nres"}',
                        help="--dqn: the before side's arm params (JSON)")
    parser.add_argument("--after-params", default='{"observation": "nres"}',
                        help="--dqn: the after side's arm params (JSON)")
    parser.add_argument("--agent-params", default="{}",
                        help="neoRL: options of the agent on both sides (JSON, AgentConfig fields)")
    parser.add_argument("--after-agent-params", default="{}",
                        help="neoRL: options of the after side's agent on top of --agent-params "
                             "(JSON), e.g. '{\"ovf_storage\": \"sparse\"}' against one tree")
    for side in ("before", "after"):
        parser.add_argument(f"--{side}-loop", choices=("lean", "collector"), default="lean",
                            help=f"neoRL: the trainer's loop on the {side} side")
    args = parser.parse_args()
    agent_params = json.loads(args.agent_params)
    if not isinstance(agent_params, dict):
        parser.error(f"--agent-params must be a JSON object, got {args.agent_params!r}")
    loops = {"before": args.before_loop, "after": args.after_loop}
    sides = {"before": agent_params, "after": {**agent_params,
                                               **json.loads(args.after_agent_params)}}
    params = {"before": json.loads(args.before_params), "after": json.loads(args.after_params)}
    trees = {"before": args.before.resolve(), "after": args.after.resolve()}
    rates: dict[str, list[float]] = {"before": [], "after": []}
    cpu_rates: dict[str, list[float]] = {"before": [], "after": []}
    what = (f"DQN {params['before']} -> {params['after']}, R = {args.agents}" if args.dqn
            else f"{args.coupling} {agent_params or ''} -> {sides['after'] or ''}, B = "
                 f"{args.agents}, loops "
                 f"{loops['before']} -> {loops['after']}")
    print(f"{what} in {args.processes} process(es), {args.seconds:g} game s each after "
          f"{args.warmup:g} game s of warm-up; "
          f"load {os.getloadavg()[0]:.1f}")
    for repeat in range(args.repeats):
        order = ["before", "after"] if repeat % 2 == 0 else ["after", "before"]
        for name in order:
            r = run_tree(trees[name], args.agents, args.processes, args.coupling, args.seconds,
                         params[name] if args.dqn else None, sides[name], loops[name],
                         args.warmup)
            if repeat == 0 and r["source"]:
                print(f"  {name}: {r['source']}")
            rates[name].append(r["rate"])
            cpu_rates[name].append(r["cpu_rate"])
            print(f"  repeat {repeat} {name:6s} {r['rate']:10,.0f} agent-steps/s "
                  f"({r['cpu_rate']:8,.0f} per CPU-second of a process)  RSS "
                  f"{r['rss_mib']:6.0f} MiB  reward sum {r['rewards']:.0f}  "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
    before, after = statistics.median(rates["before"]), statistics.median(rates["after"])
    print(f"median before {before:,.0f}, after {after:,.0f} agent-steps/s: "
          f"{after / before:.2f}x")
    before, after = statistics.median(cpu_rates["before"]), statistics.median(cpu_rates["after"])
    print(f"per CPU-second of a process (what a busy machine's share of the cores hides): "
          f"median before {before:,.0f}, after {after:,.0f}: {after / before:.2f}x")


if __name__ == "__main__":
    main()
