"""The same study on the local backend and on a local Ray instance: wall time, and per chunk.

Each backend runs the study from scratch in a fresh output folder, as a separate
``neorl-torch study`` process (so the Ray instance's start and stop are in its time); the order
alternates over ``--repeats`` so that a change in the machine's load hits both. (CPU time is not
reported: Ray's worker processes are not children the study process waits for, so theirs is
lost.)

    python benchmarks/bench_backends.py configs/quickstart.yaml --runs 4 --minutes 1
    python benchmarks/bench_backends.py configs/quickstart.yaml --runs 8 --minutes 0.1 \
        --chunk-runs 1 --repeats 2          # many tiny chunks: mostly per-chunk overhead

Prints one line per run and the mean per backend; every run's digests must agree.
"""

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml


def digests(out: Path) -> dict[str, str]:
    found = {}
    for path in sorted((out / "runs").rglob("*.npz")):
        with np.load(path) as data:
            blob = b"".join(np.ascontiguousarray(data[k]).tobytes()
                            for k in ("rewards", "green", "red") if k in data)
        found[str(path.relative_to(out))] = hashlib.sha256(blob).hexdigest()[:16]
    return found


def run(config: Path, out: Path, backend: str, workers: int) -> tuple[float, str]:
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "neorl_torch.cli", "study", str(config), "--out", str(out),
         "--workers", str(workers), "--backend", backend, "--no-progress"],
        capture_output=True, text=True,
    )
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"{backend} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    chunks = next(line for line in proc.stdout.splitlines() if line.startswith("study "))
    return wall, chunks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--runs", type=int)
    parser.add_argument("--minutes", type=float)
    parser.add_argument("--chunk-runs", type=int)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    data = yaml.safe_load(Path(args.config).read_text())
    for key in ("runs", "minutes"):
        if getattr(args, key) is not None:
            data[key] = getattr(args, key)
            for arm in data["arms"]:
                arm.pop(key, None)
    if args.chunk_runs is not None:
        data["chunk_runs"] = args.chunk_runs
    with tempfile.TemporaryDirectory(prefix="bench-backends-") as tmp:
        config = Path(tmp) / "study.yaml"
        config.write_text(yaml.safe_dump(data, sort_keys=False))
        times: dict[str, list[float]] = {"local": [], "ray": []}
        reference = None
        for repeat in range(args.repeats):
            order = ("local", "ray") if repeat % 2 == 0 else ("ray", "local")
            for backend in order:
                out = Path(tmp) / f"{backend}{repeat}"
                wall, chunks = run(config, out, backend, args.workers)
                found = digests(out)
                reference = reference or found
                same = "same run files" if found == reference else "RUN FILES DIFFER"
                print(f"{backend:5s} wall {wall:7.1f} s  {same}  ({chunks})", flush=True)
                times[backend].append(wall)
        count = int(chunks.split(", ")[-1].split(" chunks")[0].rsplit(" ", 1)[-1])
        mean = {b: float(np.mean(t)) for b, t in times.items()}
        print(f"load average at the end: {os.getloadavg()[0]:.1f}")
        for backend, wall in mean.items():
            print(f"mean {backend:5s}: wall {wall:.1f} s")
        extra = mean["ray"] - mean["local"]
        print(f"Ray minus local over {count} chunks: {extra:+.1f} s ({extra / count:+.2f} s per "
              f"chunk, Ray's start and stop included)")


if __name__ == "__main__":
    main()
