"""Where a DQN NRES chunk's time goes: its lean loop under cProfile, per gradient step, by phase.

    python benchmarks/dqn_profile.py --runs 20 --minutes 1 --first-layer exact
    python benchmarks/dqn_profile.py --runs 20 --minutes 1 --first-layer lazy

One chunk of the DQN NRES arm (the defaults of ``configs/quickstart.yaml``'s arm; learning from
game step 1000, one gradient step every 4 game steps), one thread, after a short chunk that
compiles the kernels, timed in CPU seconds of the process (what other jobs on the machine take
is left out). Each phase sums the functions it names (own time, ``tottime``; the engine's
step with what it calls); "the rest" is the loop's Python and the small torch calls (replay
indexing, epsilon draws, recording). Figures are milliseconds per gradient step (the whole
chunk's time, acting included, divided by its gradient steps) and shares of the chunk.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

#: phase -> the functions (name as cProfile shows it) whose own time it sums.
PHASES = {
    "gradient steps (compiled learn_steps, run by run)": ("learn_steps", "learn"),
    "acting: first layer (compiled row sums)": ("rows_forward", "first_layer"),
    "acting: hidden layers (baddbmm, relu)": ("<built-in method torch.baddbmm>",
                                             "<built-in method torch.relu>",
                                             "<built-in method torch.relu_>", "forward"),
    "NRES inputs (nres_sparse)": ("nres_sparse", "inputs"),
}
#: phases timed with what they call (cumulative time).
CUMULATIVE = {"env (engine step, observation)": ("_step_compiled", "observation")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="R, runs in the chunk")
    parser.add_argument("--minutes", type=float, default=1.0, help="game minutes")
    parser.add_argument("--first-layer", default="exact", help="exact or lazy")
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--top", type=int, default=0, help="list the rest's largest functions")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    from neorl_torch.baselines import dqn
    from neorl_torch.envs import WaterWorldConfig
    from neorl_torch.train.chunks import ChunkRequest

    params = {"observation": "nres", "first_layer": args.first_layer}
    world = WaterWorldConfig()
    dqn.run(ChunkRequest(arm="warm-up", kind="dqn", run_ids=[0, 1], seed=1, minutes=0.05,
                         world=world, params={**params, "learning_starts": 50}))
    request = ChunkRequest(arm="DQN NRES", kind="dqn", run_ids=list(range(args.runs)),
                           seed=args.seed, minutes=args.minutes, world=world, params=params)
    profile = cProfile.Profile(time.process_time)  # CPU time: other jobs' share left out
    wall, cpu = time.perf_counter(), time.process_time()
    profile.enable()
    dqn.run(request)
    profile.disable()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    stats = pstats.Stats(profile).stats  # (file, line, name) -> (cc, nc, tottime, cumtime, ...)
    own: dict[str, float] = {}
    total: dict[str, float] = {}
    calls: dict[str, int] = {}
    for (_, _, name), (_, ncalls, tottime, cumtime, _) in stats.items():
        own[name] = own.get(name, 0.0) + tottime
        total[name] = total.get(name, 0.0) + cumtime
        calls[name] = calls.get(name, 0) + ncalls
    args_ = dqn.Args(observation="nres")
    decisions = request.minutes * 60 * world.steps_per_second - args_.learning_starts
    updates = int(decisions // args_.train_every)  # gradient steps made
    profiled = sum(own.values())
    print(f"DQN NRES, R = {args.runs}, {args.minutes:g} game min, first_layer {args.first_layer}: "
          f"wall {wall:.2f} s, CPU {cpu:.2f} s, {args.runs * args.minutes * 3000 / cpu:,.0f} "
          f"agent-steps per CPU-second (under cProfile), {updates} gradient steps")
    print(f"{'phase':<44} {'ms per step':>12} {'share':>7}")
    accounted = 0.0
    table = [(phase, sum(own.get(n, 0.0) for n in names)) for phase, names in PHASES.items()]
    table += [(phase, sum(total.get(n, 0.0) for n in names))
              for phase, names in CUMULATIVE.items()]
    for phase, seconds in table:
        accounted += seconds
        if seconds > 0:
            print(f"{phase:<44} {1e3 * seconds / max(updates, 1):>12.2f} "
                  f"{seconds / profiled:>7.1%}")
    rest = profiled - accounted
    named = {n for names in (*PHASES.values(), *CUMULATIVE.values()) for n in names}
    others = sorted(((t, n) for n, t in own.items() if n not in named), reverse=True)
    if args.top:
        print(f"the rest's largest ({args.top}):")
        for seconds, name in others[: args.top]:
            print(f"  {name[:60]:<60} {1e3 * seconds / max(updates, 1):>8.2f} ms per step "
                  f"({calls[name]} calls)")
    print(f"{'the rest (loop, replay, loss, small calls)':<44} "
          f"{1e3 * rest / max(updates, 1):>12.2f} {rest / profiled:>7.1%}")
    print(f"{'all':<44} {1e3 * profiled / max(updates, 1):>12.2f} {1:>7.1%}")


if __name__ == "__main__":
    main()
