"""Benchmark: agent-steps per second of B independent neoRL PC+OVC agents, learning online.

Two agents: the paper's PC+OVC agent (N2-N13, dense OVF storage) and the recommended one of
configs/neorl-recommended.yaml with the maze options (N5-N13, velocity tiles 5, count steps, ...;
sparse OVF storage, per-map only), each after ``--warmup`` game seconds of learning (the
recommended agent's stored rows grow with them).

An agent-step is one env step of one world, the agent's action and its OVF update (a torchrl
Collector feeding 0.2 s batches to NeoRLAgent.learn, exactly as training does). Reported for the
per-map and all-maps couplings:

- one process, one thread; the same through the torchrl Collector instead of the trainer's lean
  loop; one process, two threads (numba and torch);
- two processes with B/2 agents each, run at the same time (how studies use both cores);

beside each, the memory bandwidth of the same process measured right after it (a plain copy and a
random-row gather) and the rate as a fraction of the bound that bandwidth implies for the bytes of
weights an agent-step touches;

with the bytes of weights each agent-step touches and the resident memory of the process (each
measurement runs in a fresh process; a bare process with the libraries imported holds about
415 MiB).

    python benchmarks/bench_agent.py [--agents 100] [--seconds 20]
    python benchmarks/bench_agent.py --scaling 25,50,100,200,400   # cost per step against B

``--scaling`` measures one process, one thread, per-map, at each B and fits the cost of one
step as ``fixed + B * per_agent`` (least squares): the fixed part is what every step pays
whatever the batch (env wrapper, collector, TensorDict, kernel launches), the per-agent part
what each agent adds (physics, tile indices, weights moved).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time

from neorl_torch.threads import single_thread_libraries


def bandwidth(weight_bytes: int, seconds: float = 0.5) -> dict:
    """This process's memory bandwidth now, in GB/s: a plain copy and a random-row gather.

    The copy streams a 256 MiB array into another (bytes read plus written). The gather reads
    rows of 2 KiB (the size of a block's rows at the finest resolutions) at random from a buffer
    as large as the agents' weights (at least 64 MiB, so it is not cached), as an agent-step reads
    its weights. Each is timed for about ``seconds`` and the best repeat is kept.
    """
    import numpy as np

    from neorl_torch.agent._ovf_kernels import gather_rows

    a = np.ones(2**26, dtype=np.float32)
    b = np.empty_like(a)
    best_copy = _best_rate(lambda: np.copyto(b, a), 2 * a.nbytes, seconds)
    row = 512  # floats
    table = np.ones((max(weight_bytes, 2**26) // (4 * row), row), dtype=np.float32)
    rows = np.random.default_rng(0).integers(0, table.shape[0], 20_000)
    gather_rows(table, rows[:10])  # compile
    best_gather = _best_rate(lambda: gather_rows(table, rows), rows.size * row * 4, seconds)
    return {"copy_gbps": best_copy / 1e9, "gather_gbps": best_gather / 1e9}


def _best_rate(work, nbytes: int, seconds: float) -> float:
    work()
    best, start = 0.0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        t = time.perf_counter()
        work()
        best = max(best, nbytes / (time.perf_counter() - t))
    return best


def _rss_mib() -> float:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


#: The recommended agent's options (configs/paper-scale-recommended.yaml) beyond PC+OVC.
RECOMMENDED = {"resolutions": [5, 7, 11, 13], "aversion_balance": True, "step_size": "count",
               "gamma": 0.95, "exploration_bonus": 0.1, "velocity_tiles": 5}
AGENTS = {"paper": {}, "recommended": RECOMMENDED}


def measure(agents: int, coupling: str, threads: int, game_seconds: float, seed: int = 0,
            lean: bool = True, options: dict | None = None, warmup: float = 2.0) -> dict:
    """Train ``agents`` PC+OVC agents for ``game_seconds`` (after a warm-up); return the rates.

    The process's memory bandwidth is measured right after (:func:`bandwidth`); ``lean=False``
    trains through the torchrl Collector instead of the trainer's lean loop.
    """
    import torch

    from neorl_torch.agent.config import AgentConfig
    from neorl_torch.train.config import TrainConfig
    from neorl_torch.train.trainer import NeoRLTrainer

    config = TrainConfig(
        name="bench", runs=agents, minutes=(game_seconds + warmup) / 60, seed=seed,
        agent=AgentConfig(modalities=["pc", "ovc"], coupling=coupling, **(options or {})),
        threads=threads, value_map_every_minutes=0, checkpoint_every_seconds=1e9,
    )
    trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False, lean=lean)
    marks = {}
    steps_per_second = trainer.world.steps_per_second

    def mark(trainer: NeoRLTrainer, step: int) -> None:
        if step >= warmup * steps_per_second and "start" not in marks:
            marks["start"] = (time.perf_counter(), step)

    trainer.on_phase = mark
    trainer.train(resume=False)
    end = time.perf_counter()
    t0, step0 = marks["start"]
    steps = trainer.step - step0
    torch.set_num_threads(1)
    rss = _rss_mib()
    return {
        "agent_steps_per_s": agents * steps / (end - t0),
        "bytes_per_agent_step": trainer.agent.bytes_touched_per_agent_step(),
        "weight_mib": trainer.agent.weight_bytes() / 2**20,
        "rss_mib": rss,
        **bandwidth(trainer.agent.weight_bytes()),
    }


def _child(args: tuple) -> dict:
    return measure(*args)


def _in_fresh_processes(context, processes: int, calls: list[tuple],
                        initializer=None) -> list[dict]:
    """``measure(*call)`` for each call, spread over ``processes`` new worker processes.

    The pool is closed and joined rather than terminated (what leaving a ``with`` block does):
    a terminated worker never runs its exit handlers, and the semaphores it had made (tqdm's
    lock, torchrl's) were then reported as leaked when the benchmark ended.
    """
    pool = context.Pool(processes, initializer=initializer)
    try:
        results = pool.map(_child, calls)
    except BaseException:
        pool.terminate()
        raise
    pool.close()
    pool.join()
    return results


def scaling(batch_sizes: list[int], game_seconds: float) -> None:
    """Print agent-steps/s and ms per step at each B, and the fitted fixed and per-agent costs."""
    import numpy as np

    context = multiprocessing.get_context("spawn")
    print(f"neoRL PC+OVC multi-resolution, per-map, 1 process, 1 thread, {game_seconds:g} game s "
          f"after a 2 s warm-up")
    print(f"{'B':>5} {'agent-steps/s':>14} {'ms per step':>12} {'RSS MiB':>8}")
    ms = []
    for B in batch_sizes:
        r = _in_fresh_processes(context, 1, [(B, "per-map", 1, game_seconds)],
                                single_thread_libraries)[0]
        ms.append(B / r["agent_steps_per_s"] * 1e3)
        print(f"{B:>5} {r['agent_steps_per_s']:>14,.0f} {ms[-1]:>12.3f} {r['rss_mib']:>8.0f}",
              flush=True)
    if len(batch_sizes) >= 2:
        per_agent, fixed = np.polyfit(batch_sizes, ms, 1)
        print(f"fit: {fixed:.3f} ms fixed + {per_agent * 1e3:.2f} us per agent, per step; "
              f"two processes of B/2 reach 100,000 agent-steps/s at B = 100 only if the fixed "
              f"part is below {1.0 - 50 * per_agent:.3f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=100, help="B, independent agents")
    parser.add_argument("--seconds", type=float, default=20.0, help="game seconds measured")
    parser.add_argument("--couplings", default="per-map,all-maps",
                        help="couplings of the paper's agent (the recommended one: per-map)")
    parser.add_argument("--agent-kinds", default="paper,recommended",
                        help=f"which agents, of {sorted(AGENTS)}")
    parser.add_argument("--warmup", type=float, default=2.0,
                        help="game seconds learned before the timing starts")
    parser.add_argument("--scaling", help="comma-separated B values: fit fixed + B * per-agent")
    args = parser.parse_args()
    if args.scaling:
        scaling(sorted(int(b) for b in args.scaling.split(",")), args.seconds)
        return
    B = args.agents
    print(f"neoRL PC+OVC agents, B = {B}, {args.seconds:g} game s "
          f"after a {args.warmup:g} s warm-up; cores: {os.cpu_count()}; load average "
          f"{os.getloadavg()[0]:.1f}")
    print("bounds: the agent-steps/s this process's memory bandwidth would allow if an agent-step "
          "cost only its bytes of weights, by a plain copy (copy) or a random 2 KiB-row gather "
          "(gather), measured in the same process right after; 'of copy' = rate / that bound")
    print(f"{'agent coupling':<17} {'setup':<36} {'agent-steps/s':>14} {'ratio':>6} "
          f"{'B/agent-step':>13} {'weights MiB':>12} {'RSS MiB':>8} {'copy GB/s':>10} "
          f"{'gather GB/s':>12} {'of copy':>8} {'of gather':>10}")
    # Every measurement runs in a fresh process, so its resident memory is its own; the
    # two-process runs size numba's and OpenMP's pools to one thread before they start, as the
    # study runner does (neorl_torch.threads.single_thread_libraries).
    context = multiprocessing.get_context("spawn")
    setups = [(kind, coupling) for kind in args.agent_kinds.split(",")
              for coupling in (args.couplings.split(",") if kind == "paper" else ["per-map"])]
    for kind, coupling in setups:
        options, label = AGENTS[kind], f"{kind[:5]} {coupling}"
        common = (options, args.warmup)
        base = _in_fresh_processes(context, 1, [(B, coupling, 1, args.seconds, 0, True,
                                                 *common)])[0]
        rows = [("1 process, 1 thread", base)]
        if kind == "paper":
            rows.append(("1 process, 1 thread, Collector loop", _in_fresh_processes(
                context, 1, [(B, coupling, 1, args.seconds, 0, False, *common)])[0]))
            rows.append(("1 process, 2 threads", _in_fresh_processes(
                context, 1, [(B, coupling, 2, args.seconds, 0, True, *common)])[0]))
        halves = _in_fresh_processes(context, 2, [(B // 2, coupling, 1, args.seconds, s, True,
                                                   *common) for s in (0, 1)],
                                     single_thread_libraries)
        both = {key: sum(h[key] for h in halves) for key in halves[0]}
        both["bytes_per_agent_step"] = halves[0]["bytes_per_agent_step"]
        rows.append((f"2 processes x {B // 2} agents (sum)", both))
        for name, r in rows:
            rate, nbytes = r["agent_steps_per_s"], r["bytes_per_agent_step"]
            print(
                f"{label:<17} {name:<36} {rate:>14,.0f} "
                f"{rate / base['agent_steps_per_s']:>5.2f}x "
                f"{nbytes:>13,} {r['weight_mib']:>12.1f} {r['rss_mib']:>8.0f} "
                f"{r['copy_gbps']:>10.1f} {r['gather_gbps']:>12.1f} "
                f"{rate * nbytes / (r['copy_gbps'] * 1e9):>8.1%} "
                f"{rate * nbytes / (r['gather_gbps'] * 1e9):>10.1%}"
            )

if __name__ == "__main__":
    main()
