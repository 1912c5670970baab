"""WaterWorld throughput: world-steps per second of each face, and where a batched step's time goes.

Run with ``make bench`` (or ``python benchmarks/bench_env.py``); it takes well under a minute.

Measured, each with uniform-random actions drawn in advance (so drawing them is not timed):

(a) the Gymnasium single env from ``gymnasium.make`` in a plain Python loop;
(b) the torchrl env ``WaterWorldTorchEnv`` at B = 1, 16, 100, stepped by hand as a learner does
    (``td = env.step(td); td = step_mdp(td)``, so every tensor a learner reads is built), and once
    through ``env.rollout(T, break_when_any_done=False)`` at B = 100;
(c) the Gymnasium vector env ``WaterWorldVectorEnv`` at B = 1, 16, 100.

A world-step is one world advanced by one step of dt; a batched step of B worlds counts B.
Then one torchrl step at B = 100 is split into its parts by timing each pymunk call, the engine's
own numpy code and the tensordict building around it.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from torchrl.envs.utils import step_mdp

import neorl_torch.envs  # noqa: F401  (registers neorl_torch/WaterWorld-v0)
import neorl_torch.envs.engine as engine_module
from neorl_torch import keys
from neorl_torch.envs import WaterWorldEngine, WaterWorldVectorEnv
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv

ENV_ID = "neorl_torch/WaterWorld-v0"
BATCHES = (1, 16, 100)
WARMUP_STEPS = 200
ACTION_BLOCK = 1024  # pre-drawn actions, cycled
#: The engine's physics names (engine.physics) and the implementation each is.
_IMPLEMENTATION = {"numba": "compiled", "pymunk": "reference"}


def measure(step: Callable[[int], None], num_worlds: int, seconds: float) -> float:
    """World-steps per second of ``step(t)``, run for about ``seconds`` after a warm-up."""
    for t in range(WARMUP_STEPS):
        step(t)
    steps, chunk = 0, 100
    start = time.perf_counter()
    while True:
        for t in range(steps, steps + chunk):
            step(t)
        steps += chunk
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return steps * num_worlds / elapsed


def bench_gym_single(seconds: float) -> float:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 4, ACTION_BLOCK).tolist()

    def step(t: int) -> None:
        env.step(actions[t % ACTION_BLOCK])

    return measure(step, 1, seconds)


def bench_torchrl(num_worlds: int, seconds: float, physics: str = "numba") -> float:
    env = WaterWorldTorchEnv(num_worlds, seed=0)
    if physics != env.engine.physics:
        env.engine = WaterWorldEngine(env.config, num_worlds, seed=0,
                                      implementation=_IMPLEMENTATION[physics])
    td = env.reset()
    generator = torch.Generator().manual_seed(0)
    actions = torch.randint(0, 4, (ACTION_BLOCK, num_worlds), generator=generator)

    def step(t: int) -> None:
        nonlocal td
        td[keys.ACTION] = actions[t % ACTION_BLOCK]
        td = step_mdp(env.step(td))

    return measure(step, num_worlds, seconds)


def bench_torchrl_rollout(num_worlds: int, seconds: float, length: int = 500) -> float:
    # torchrl's own loop: random actions from the action spec, and the [B, T] stack at the end.
    env = WaterWorldTorchEnv(num_worlds, seed=0)
    env.rollout(WARMUP_STEPS, break_when_any_done=False)
    steps = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.rollout(length, break_when_any_done=False)
        steps += length
    return steps * num_worlds / (time.perf_counter() - start)


def bench_gym_vector(num_worlds: int, seconds: float) -> float:
    envs = WaterWorldVectorEnv(num_envs=num_worlds)
    envs.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 4, (ACTION_BLOCK, num_worlds))

    def step(t: int) -> None:
        envs.step(actions[t % ACTION_BLOCK])

    return measure(step, num_worlds, seconds)


class _TimedPymunkBatch:
    """Stands in for ``pymunk.batch`` inside the engine module, timing each call it forwards."""

    def __init__(self, real: object, totals: dict[str, float]) -> None:
        self._real, self._totals = real, totals

    def __getattr__(self, name: str) -> object:
        return getattr(self._real, name)

    def _timed(self, label: str, function: Callable[..., object], *args: object) -> object:
        start = time.perf_counter()
        result = function(*args)
        self._totals[label] += time.perf_counter() - start
        return result

    def set_space_bodies(self, *args: object) -> object:
        return self._timed("pymunk set bodies", self._real.set_space_bodies, *args)

    def get_space_bodies(self, *args: object) -> object:
        return self._timed("pymunk get bodies", self._real.get_space_bodies, *args)

    def get_space_arbiters(self, *args: object) -> object:
        return self._timed("pymunk get arbiters", self._real.get_space_arbiters, *args)


def _timed_method(obj: object, name: str, label: str, totals: dict[str, float]) -> None:
    function = getattr(obj, name)

    def timed(*args: object, **kwargs: object) -> object:
        start = time.perf_counter()
        result = function(*args, **kwargs)
        totals[label] += time.perf_counter() - start
        return result

    setattr(obj, name, timed)


def profile_torchrl_step(num_worlds: int, steps: int, physics: str = "pymunk"
                         ) -> tuple[dict[str, float], float]:
    """Seconds per batched step spent in each part of ``env.step`` + ``step_mdp``."""
    totals: dict[str, float] = defaultdict(float)
    env = WaterWorldTorchEnv(num_worlds, seed=0)
    env.engine = engine = WaterWorldEngine(env.config, num_worlds, seed=0,
                                           implementation=_IMPLEMENTATION[physics])
    real_pmb = engine_module.pmb
    engine_module.pmb = _TimedPymunkBatch(real_pmb, totals)
    try:
        if physics == "pymunk":
            _timed_method(engine._space, "step", "pymunk space.step (3 per step)", totals)
            _timed_method(engine, "_advance", "_advance", totals)
        _timed_method(engine, "step", "engine.step", totals)
        _timed_method(env, "_state", "_state", totals)
        td = env.reset()
        actions = torch.randint(0, 4, (ACTION_BLOCK, num_worlds),
                                generator=torch.Generator().manual_seed(0))
        for t in range(WARMUP_STEPS):
            td[keys.ACTION] = actions[t % ACTION_BLOCK]
            td = step_mdp(env.step(td))
        totals.clear()
        start = time.perf_counter()
        for t in range(steps):
            td[keys.ACTION] = actions[t % ACTION_BLOCK]
            td = step_mdp(env.step(td))
        wall = time.perf_counter() - start
    finally:
        engine_module.pmb = real_pmb
    per_step = {label: seconds / steps for label, seconds in totals.items()}
    return per_step, wall / steps


def print_profile(num_worlds: int, steps: int, physics: str = "pymunk") -> None:
    per, wall = profile_torchrl_step(num_worlds, steps, physics)
    per = defaultdict(float, per)
    pymunk_labels = ["pymunk set bodies", "pymunk space.step (3 per step)", "pymunk get bodies",
                     "pymunk get arbiters"]
    pymunk = sum(per[label] for label in pymunk_labels)
    if physics == "pymunk":
        rows = [(label, per[label]) for label in pymunk_labels]
        rows += [
            ("engine: contact decoding, buffers (numpy)", per["_advance"] - pymunk),
            ("engine: rule code, validation (numpy)", per["engine.step"] - per["_advance"]),
        ]
    else:
        rows = [("engine: compiled step, respawns", per["engine.step"])]
    rows += [
        ("torchrl: state tensors (_state)", per["_state"]),
        ("torchrl: EnvBase.step, TensorDict, step_mdp",
         wall - per["engine.step"] - per["_state"]),
    ]
    print(f"\nWhere one torchrl step goes at B = {num_worlds}, physics={physics!r} ({steps} "
          f"steps, instrumented: {wall * 1e6:.0f} us/step = {num_worlds / wall:,.0f} "
          f"world-steps/s)")
    print(f"{'part':46s} {'us/step':>8s} {'share':>6s}")
    for label, seconds in rows:
        print(f"{label:46s} {seconds * 1e6:8.1f} {seconds / wall:6.1%}")
    if physics == "pymunk":
        print(f"{'  of which pymunk (set/step/get/arbiters)':46s} {pymunk * 1e6:8.1f} "
              f"{pymunk / wall:6.1%}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="timed seconds per measurement")
    args = parser.parse_args()
    print(f"WaterWorld benchmark: torch {torch.__version__}, {torch.get_num_threads()} torch "
          f"threads, {args.seconds:g} s per measurement, world-steps per second (ws/s)")

    base = bench_gym_single(args.seconds)
    rows = [("(a) gymnasium.make single env", 1, base)]
    for B in BATCHES:
        rows.append(("(b) torchrl step + step_mdp", B, bench_torchrl(B, args.seconds)))
    rows.append(("(b) the same, physics='pymunk'", 100, bench_torchrl(100, args.seconds, "pymunk")))
    rows.append(("(b) torchrl env.rollout(500)", 100, bench_torchrl_rollout(100, args.seconds)))
    for B in BATCHES:
        rows.append(("(c) gymnasium vector env", B, bench_gym_vector(B, args.seconds)))

    print(f"\n{'face':32s} {'B':>4s} {'ws/s':>10s} {'us/step':>8s} {'vs (a)':>7s}")
    for name, B, rate in rows:
        print(f"{name:32s} {B:4d} {rate:10,.0f} {B / rate * 1e6:8.1f} {rate / base:6.1f}x")

    target = 150_000
    rate_100 = rows[3][2]
    verdict = "meets" if rate_100 >= target else "misses"
    print(f"\ntorchrl at B = 100, tensors included: {rate_100:,.0f} ws/s ({verdict} the "
          f"{target:,} ws/s aim)")
    print_profile(100, 2000, "pymunk")
    print_profile(100, 2000, "numba")


if __name__ == "__main__":
    main()
