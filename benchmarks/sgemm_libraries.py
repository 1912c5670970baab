"""The DQN step's matrix products on MKL's and on scipy's sgemm, one thread, microseconds each.

    python benchmarks/sgemm_libraries.py

Each library is timed in a child process of its own (``NEORL_TORCH_SGEMM``), the two
alternating ``--repeats`` times; the shapes are those of ``dqn_step`` at its defaults (a
minibatch of 64, its 128 states and next states, 128 hidden units, 4 actions, the vector
observation's 12 inputs). Every product goes to the library asked for here (the step itself
sends those with fewer than ``NARROW_BELOW`` output columns to scipy's, for the 4-column row's
sake).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys

#: (name, M, K, N, trans_a, trans_b): out [M, N] = op(a) @ op(b).
SHAPES = (
    ("forward 128 samples, 128 -> 128", 128, 128, 128, False, True),
    ("forward 128 samples, 128 -> 4", 128, 128, 4, False, True),
    ("forward 128 samples, 12 -> 128", 128, 12, 128, False, True),
    ("weight gradient 128 x 128, 64 samples", 128, 64, 128, True, False),
    ("input gradient 64 samples, 128 -> 128", 64, 128, 128, False, False),
)

CHILD = """
from neorl_torch.threads import single_thread_libraries
single_thread_libraries()
import time, sys, numpy as np
from numba import njit
import torch
torch.set_num_threads(1)
from neorl_torch.baselines import _sgemm
_sgemm.NARROW_BELOW = 0  # read when loop compiles: every product to the library asked for
@njit
def loop(a, b, out, ta, tb, n):
    for _ in range(n):
        _sgemm.sgemm(a, b, out, ta, tb)
rng = np.random.default_rng(0)
for name, M, K, N, ta, tb in SHAPES:
    a = rng.random((K, M) if ta else (M, K), dtype=np.float32)
    b = rng.random((N, K) if tb else (K, N), dtype=np.float32)
    out = np.empty((M, N), np.float32)
    loop(a, b, out, ta, tb, 10)
    best = 1e9
    for _ in range(5):
        t0 = time.perf_counter()
        loop(a, b, out, ta, tb, 500)
        best = min(best, (time.perf_counter() - t0) / 500)
    print(_sgemm.LIBRARY, best * 1e6)
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    times: dict[str, list[list[float]]] = {"mkl": [], "scipy": []}
    for repeat in range(args.repeats):
        order = ("mkl", "scipy") if repeat % 2 == 0 else ("scipy", "mkl")
        for library in order:
            env = {**os.environ, "NEORL_TORCH_SGEMM": library}
            child = subprocess.run([sys.executable, "-c", f"SHAPES = {SHAPES!r}\n{CHILD}"],
                                   env=env, capture_output=True, text=True, check=True)
            lines = [line.split() for line in child.stdout.splitlines()]
            if lines[0][0] != library:
                sys.exit(f"asked for {library}, got {lines[0][0]} (torch has no MKL sgemm here)")
            times[library].append([float(t) for _, t in lines])
    print(f"{'product':42s} {'MKL us':>8s} {'scipy us':>9s} {'ratio':>6s}  (medians of "
          f"{args.repeats}, best of 5 x 500 calls each)")
    for i, (name, M, K, N, *_) in enumerate(SHAPES):
        mkl = statistics.median(t[i] for t in times["mkl"])
        scipy = statistics.median(t[i] for t in times["scipy"])
        print(f"{name:42s} {mkl:8.2f} {scipy:9.2f} {scipy / mkl:5.2f}x  "
              f"({2 * M * K * N / mkl / 1e3:.0f} / {2 * M * K * N / scipy / 1e3:.0f} GFLOP/s)")


if __name__ == "__main__":
    main()
