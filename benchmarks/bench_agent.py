"""Benchmark: agent-steps per second of B independent neoRL PC+OVC agents, learning online.

An agent-step is one env step of one world, the agent's action and its OVF update (a torchrl
Collector feeding 0.2 s batches to NeoRLAgent.learn, exactly as training does). Reported for the
per-map and all-maps couplings:

- one process, one thread; one process, two threads (numba and torch);
- two processes with B/2 agents each, run at the same time (how studies use both cores);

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


def _rss_mib() -> float:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def measure(agents: int, coupling: str, threads: int, game_seconds: float, seed: int = 0) -> dict:
    """Train ``agents`` PC+OVC agents for ``game_seconds`` (after a warm-up); return the rates."""
    import torch

    from neorl_torch.config import AgentConfig, TrainConfig
    from neorl_torch.training import NeoRLTrainer

    warmup = 2.0
    config = TrainConfig(
        name="bench", runs=agents, minutes=(game_seconds + warmup) / 60, seed=seed,
        agent=AgentConfig(modalities=["pc", "ovc"], coupling=coupling),
        threads=threads, value_map_every_minutes=0, checkpoint_every_seconds=1e9,
    )
    trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False)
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
    return {
        "agent_steps_per_s": agents * steps / (end - t0),
        "bytes_per_agent_step": trainer.agent.bytes_touched_per_agent_step(),
        "weight_mib": trainer.agent.weight_bytes() / 2**20,
        "rss_mib": _rss_mib(),
    }


def _child(args: tuple) -> dict:
    return measure(*args)


def scaling(batch_sizes: list[int], game_seconds: float) -> None:
    """Print agent-steps/s and ms per step at each B, and the fitted fixed and per-agent costs."""
    import numpy as np

    context = multiprocessing.get_context("spawn")
    print(f"neoRL PC+OVC multi-resolution, per-map, 1 process, 1 thread, {game_seconds:g} game s "
          f"after a 2 s warm-up")
    print(f"{'B':>5} {'agent-steps/s':>14} {'ms per step':>12} {'RSS MiB':>8}")
    ms = []
    for B in batch_sizes:
        with context.Pool(1, initializer=single_thread_libraries) as pool:
            r = pool.apply(measure, (B, "per-map", 1, game_seconds))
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
    parser.add_argument("--couplings", default="per-map,all-maps")
    parser.add_argument("--scaling", help="comma-separated B values: fit fixed + B * per-agent")
    args = parser.parse_args()
    if args.scaling:
        scaling(sorted(int(b) for b in args.scaling.split(",")), args.seconds)
        return
    B = args.agents
    print(f"neoRL PC+OVC multi-resolution (N2..N13), B = {B} agents, {args.seconds:g} game s "
          f"after a 2 s warm-up; cores: {os.cpu_count()}")
    print(f"{'coupling':<9} {'setup':<34} {'agent-steps/s':>14} {'ratio':>6} "
          f"{'B/agent-step':>13} {'weights MiB':>12} {'RSS MiB':>8}")
    # Every measurement runs in a fresh process, so its resident memory is its own; the
    # two-process runs size numba's and OpenMP's pools to one thread before they start, as the
    # study runner does (neorl_torch.threads.single_thread_libraries).
    context = multiprocessing.get_context("spawn")
    for coupling in args.couplings.split(","):
        with context.Pool(1) as pool:
            base = pool.apply(measure, (B, coupling, 1, args.seconds))
        rows = [("1 process, 1 thread", base)]
        with context.Pool(1) as pool:
            two = pool.apply(measure, (B, coupling, 2, args.seconds))
        rows.append(("1 process, 2 threads", two))
        with context.Pool(2, initializer=single_thread_libraries) as pool:
            halves = pool.map(_child, [(B // 2, coupling, 1, args.seconds, s) for s in (0, 1)])
        both = {
            "agent_steps_per_s": sum(h["agent_steps_per_s"] for h in halves),
            "bytes_per_agent_step": halves[0]["bytes_per_agent_step"],
            "weight_mib": sum(h["weight_mib"] for h in halves),
            "rss_mib": sum(h["rss_mib"] for h in halves),
        }
        rows.append((f"2 processes x {B // 2} agents (sum)", both))
        for name, r in rows:
            print(
                f"{coupling:<9} {name:<34} {r['agent_steps_per_s']:>14,.0f} "
                f"{r['agent_steps_per_s'] / base['agent_steps_per_s']:>5.2f}x "
                f"{r['bytes_per_agent_step']:>13,} {r['weight_mib']:>12.1f} {r['rss_mib']:>8.0f}"
            )


if __name__ == "__main__":
    main()
