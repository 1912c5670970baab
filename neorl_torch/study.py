"""Comparison studies: every arm of a config, many independent runs each, resumable.

``neorl-torch study configs/<study>.yaml`` runs each arm for its runs and game minutes in worker
processes (both cores busy), chunk by chunk (a chunk is a batch of runs of one arm, simulated
together). Everything lands under one output folder:

- ``study.json``: the resolved config. Running again with a changed config for the same folder is
  refused, with a message saying what changed.
- ``runs/<arm>/run_0007.npz``: one file per finished run (reward per 0.2 s bin, catches, meta),
  written atomically as its chunk ends. A rerun skips the runs that are done; a corrupt or partial
  file is detected and its run is done again. Ctrl-C leaves every finished run intact.
- ``work/<arm>/<chunk>/``: checkpoints of chunks in progress (neoRL arms resume from them).
- ``tb/<arm>/<chunk>/``: TensorBoard logs per arm.
- ``summary.csv``, ``summary.md`` and ``proficiency.png``: per arm, final proficiency with a 95 %
  interval over runs, time to 90 % of it, agent-steps per second; the figure in the paper's style.

``neorl-torch plot <folder>`` redraws the figure and the tables from the saved runs alone.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import os
import queue as queue_module
import re
import sys
import time
import zlib
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.arms import (
    ARM_KINDS,
    TASKS,
    ArmResult,
    ChunkRequest,
    relative_cost,
    run_chunk,
    validate_params,
)
from neorl_torch.config import ConfigError, read_yaml
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.metrics import (
    BIN_SECONDS,
    mean_interval,
    reward_rate,
    steps_per_bin_for,
    summarize,
    window_rate,
)
from neorl_torch.threads import single_thread_libraries

RUN_FILE_VERSION = 1
MAX_CHUNK_RUNS = 25


@dataclass
class ArmSpec:
    """One arm of a study."""

    name: str
    """label in tables and figures"""
    kind: str
    """learner kind: one of neorl_torch.arms.ARM_KINDS"""
    params: dict[str, Any] = field(default_factory=dict)
    """the kind's parameters"""
    runs: int = 0
    """independent runs (0: the study's default)"""
    minutes: float = 0.0
    """game minutes per run (0: the study's default)"""

    @property
    def slug(self) -> str:
        """The arm's folder name."""
        return re.sub(r"[^A-Za-z0-9_.-]+", "-", self.name).strip("-") or "arm"


@dataclass
class StudySpec:
    """A comparison study: arms that run side by side on the same environment and budget."""

    name: str
    """study name (default output folder results/<name>)"""
    arms: list[ArmSpec]
    """the arms"""
    runs: int = 20
    """independent runs per arm"""
    minutes: float = 15.0
    """game minutes per run"""
    seed: int = 0
    """study seed; run r of arm A draws from (seed, A, r)"""
    env: dict[str, Any] = field(default_factory=dict)
    """parameters of the task for every arm (WaterWorldConfig or WaterMazeConfig fields)"""
    task: str = "waterworld"
    """the task every arm runs on: waterworld or watermaze"""
    chunk_runs: int = 0
    """runs simulated together in one chunk (0: as few chunks per arm as keep the workers busy,
    at most 25 runs each; see ``auto_chunk_runs``)"""
    description: str = ""
    """what the study shows"""

    def world(self) -> Any:
        """The environment of every arm (a WaterWorldConfig or a WaterMazeConfig)."""
        if self.task == "watermaze":
            from neorl_torch.envs.watermaze import WaterMazeConfig

            env = dict(self.env)
            if isinstance(env.get("platform_position"), list):
                env["platform_position"] = tuple(env["platform_position"])
            return WaterMazeConfig(**env)
        return WaterWorldConfig(**self.env)

    def arm_seed(self, arm: ArmSpec) -> int:
        """The arm's seed, derived from the study seed and the arm's name."""
        entropy = np.random.SeedSequence(self.seed, spawn_key=(zlib.crc32(arm.name.encode()),))
        return int(entropy.generate_state(1, np.uint32)[0])

    def resolved(self) -> dict[str, Any]:
        """The config with every default filled in: what ``study.json`` holds."""
        data = dataclasses.asdict(self)
        data["env"] = dataclasses.asdict(self.world())
        for arm in data["arms"]:
            arm["runs"] = arm["runs"] or self.runs
            arm["minutes"] = arm["minutes"] or self.minutes
        return data

    def arm_runs(self, arm: ArmSpec) -> int:
        """Runs of an arm."""
        return arm.runs or self.runs

    def arm_minutes(self, arm: ArmSpec) -> float:
        """Game minutes per run of an arm."""
        return arm.minutes or self.minutes


# ---------------------------------------------------------------------- config
def load_study(path: str | Path, overrides: dict[str, Any] | None = None) -> StudySpec:
    """Read and check a study config; unknown keys and bad values raise :class:`ConfigError`."""
    data = read_yaml(path)
    if "arms" not in data:
        raise ConfigError(f"study config {str(path)!r} needs an 'arms' list")
    allowed = {f.name for f in dataclasses.fields(StudySpec)}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]}; allowed keys: {sorted(allowed)}")
    data.setdefault("name", Path(path).stem)
    for key, value in (overrides or {}).items():
        if value is not None:
            data[key] = value
            for arm in data["arms"]:
                if isinstance(arm, dict):
                    arm.pop(key, None)
    arms_data = data.pop("arms")
    if not isinstance(arms_data, list) or not arms_data:
        raise ConfigError("arms must be a non-empty list of arms")
    arm_keys = {f.name for f in dataclasses.fields(ArmSpec)}
    arms = []
    for i, arm in enumerate(arms_data):
        if not isinstance(arm, dict):
            raise ConfigError(f"arms[{i}] must be a mapping, got {arm!r}")
        bad = sorted(set(arm) - arm_keys)
        if bad:
            raise ConfigError(f"unknown key arms[{i}].{bad[0]}; allowed keys: {sorted(arm_keys)}")
        if "name" not in arm or "kind" not in arm:
            raise ConfigError(f"arms[{i}] needs a name and a kind")
        arms.append(ArmSpec(**arm))
    study = StudySpec(arms=arms, **data)
    validate_study(study)
    return study


def validate_study(study: StudySpec) -> None:
    """Check every value of a study; raise :class:`ConfigError` naming the bad one."""
    if not isinstance(study.name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", study.name):
        raise ConfigError(f"name must be letters, digits, '_', '.', '-', got {study.name!r}")
    for key, value, low in (("runs", study.runs, 1), ("seed", study.seed, 0),
                            ("chunk_runs", study.chunk_runs, 0)):
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise ConfigError(f"{key} must be an integer >= {low}, got {key}={value!r}")
    if not (isinstance(study.minutes, (int, float)) and math.isfinite(study.minutes)
            and study.minutes > 0):
        raise ConfigError(f"minutes must be a number > 0, got minutes={study.minutes!r}")
    if study.task not in TASKS:
        raise ConfigError(f"task must be 'waterworld' or 'watermaze', got task={study.task!r}")
    try:
        world = study.world()
    except (TypeError, ValueError) as error:
        raise ConfigError(f"env: {error}") from None
    steps_per_bin_for(BIN_SECONDS, world.dt)
    names = [arm.name for arm in study.arms]
    slugs = [arm.slug for arm in study.arms]
    if len(set(names)) != len(names) or len(set(slugs)) != len(slugs):
        raise ConfigError(f"arm names must be distinct (also as folder names), got {names}")
    for arm in study.arms:
        where = f"arm {arm.name!r}"
        if not isinstance(arm.name, str) or not arm.name:
            raise ConfigError(f"arm names must be non-empty strings, got {arm.name!r}")
        if arm.kind not in ARM_KINDS:
            raise ConfigError(f"{where}: kind must be one of {sorted(ARM_KINDS)}, got {arm.kind!r}")
        if not isinstance(arm.params, dict):
            raise ConfigError(f"{where}: params must be a mapping, got {arm.params!r}")
        if not isinstance(arm.runs, int) or arm.runs < 0:
            raise ConfigError(f"{where}: runs must be an integer >= 1, got {arm.runs!r}")
        if not isinstance(arm.minutes, (int, float)) or arm.minutes < 0:
            raise ConfigError(f"{where}: minutes must be a number > 0, got {arm.minutes!r}")
        try:
            validate_params(arm.kind, arm.params, f"{where} params", study.task)
        except ConfigError:
            raise
        except ValueError as error:
            raise ConfigError(f"{where}: {error}") from None


def describe_changes(old: Any, new: Any, path: str = "") -> list[str]:
    """Differences between two resolved configs, one line per changed leaf."""
    if isinstance(old, dict) and isinstance(new, dict):
        lines = []
        for key in sorted(set(old) | set(new), key=str):
            where = f"{path}.{key}" if path else str(key)
            if key not in old:
                lines.append(f"{where}: added ({new[key]!r})")
            elif key not in new:
                lines.append(f"{where}: removed (was {old[key]!r})")
            else:
                lines += describe_changes(old[key], new[key], where)
        return lines
    if isinstance(old, list) and isinstance(new, list) and path.endswith("arms"):
        old_by = {a.get("name"): a for a in old}
        new_by = {a.get("name"): a for a in new}
        return describe_changes(old_by, new_by, path)
    if old != new:
        return [f"{path}: {old!r} -> {new!r}"]
    return []


# ---------------------------------------------------------------------- run files
def _run_path(out: Path, arm: ArmSpec, run: int) -> Path:
    return out / "runs" / arm.slug / f"run_{run:04d}.npz"


def _arm_fingerprint(study: StudySpec, arm: ArmSpec) -> str:
    resolved = {
        "arm": {"name": arm.name, "kind": arm.kind, "params": arm.params},
        "env": dataclasses.asdict(study.world()),
        "seed": study.arm_seed(arm),
        "minutes": study.arm_minutes(arm),
    }
    return f"{zlib.crc32(json.dumps(resolved, sort_keys=True).encode()):08x}"


def expected_bins(study: StudySpec, arm: ArmSpec) -> int:
    """0.2 s bins of a complete run of the arm."""
    return round(study.arm_minutes(arm) * 60 / BIN_SECONDS + 1e-9)


def write_run(path: Path, rewards: np.ndarray, meta: dict[str, Any],
              green: np.ndarray | None = None, red: np.ndarray | None = None) -> None:
    """Write one run's file atomically (temporary file in the same folder, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    arrays = {"rewards": np.asarray(rewards, dtype=np.float32), "meta": np.array(json.dumps(meta))}
    if green is not None:
        arrays["green"] = np.asarray(green, dtype=np.int32)
    if red is not None:
        arrays["red"] = np.asarray(red, dtype=np.int32)
    np.savez(buffer, **arrays)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as handle:
        handle.write(buffer.getvalue())
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def read_run(path: Path, fingerprint: str, nbins: int) -> dict[str, Any] | None:
    """A run file's contents, or None if it is missing, corrupt, partial or from another config."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            rewards = np.asarray(data["rewards"], dtype=np.float64)
            meta = json.loads(str(data["meta"]))
            green = data["green"].copy() if "green" in data else None
            red = data["red"].copy() if "red" in data else None
    except Exception:
        return None
    if (
        meta.get("version") != RUN_FILE_VERSION
        or meta.get("fingerprint") != fingerprint
        or rewards.shape != (nbins,)
        or not np.isfinite(rewards).all()
    ):
        return None
    return {"rewards": rewards, "meta": meta, "green": green, "red": red}


# ---------------------------------------------------------------------- running
@dataclass
class _Job:
    arm: ArmSpec
    run_ids: list[int]
    request: ChunkRequest

    @property
    def key(self) -> str:
        return f"{self.arm.slug}/{self.run_ids[0]:04d}-{self.run_ids[-1]:04d}"


#: The progress queue of a worker process (set by :func:`_init_worker`).
_PROGRESS_QUEUE: Any = None


def _init_worker(queue: Any = None) -> None:
    """Worker start: one thread per library, die with the study, report progress to ``queue``.

    Two workers whose numba thread pools were sized for every core slowed each other down more
    than tenfold on this 2-core machine (1,450 -> 95 agent-steps/s each for 4 latent water-maze
    agents); ``torch.set_num_threads`` later is not enough, so the sizes are set here, before
    numba and torch start their pools. On Linux the worker also asks to be killed when the study
    process dies: a study stopped with ``kill`` (no Ctrl-C reaches its workers) must not leave
    workers computing chunks nobody will store.
    """
    global _PROGRESS_QUEUE
    single_thread_libraries()
    _PROGRESS_QUEUE = queue
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL))
        if os.getppid() == 1:  # the study died before the request took effect
            os._exit(1)


def _worker(request: ChunkRequest, key: str) -> ArmResult:
    """Run one chunk in a worker process, reporting progress through the worker's queue."""
    if _PROGRESS_QUEUE is not None:
        request.progress = lambda minutes: _PROGRESS_QUEUE.put((key, minutes))
    return run_chunk(request)


def auto_chunk_runs(runs: int, num_arms: int, workers: int) -> int:
    """Runs per chunk when the config leaves ``chunk_runs`` at 0.

    As few chunks per arm as keep every worker busy: ``ceil(workers / num_arms)`` chunks, of at
    most ``MAX_CHUNK_RUNS`` runs. Fewer, larger chunks are faster because a step of a chunk costs
    about 1.0 ms fixed (env wrapper, collector, TensorDict) plus 9.8 us per run (neoRL PC+OVC,
    per-map; ``benchmarks/bench_agent.py --scaling``, in the README's Speed section): a study
    of several arms runs each arm as one chunk of up to 25 runs rather than splitting it over
    the workers. A single-arm study still splits its runs over the workers.
    """
    chunks_per_arm = max(1, math.ceil(max(workers, 1) / max(num_arms, 1)))
    return min(MAX_CHUNK_RUNS, max(1, math.ceil(runs / chunks_per_arm)))


def plan_jobs(study: StudySpec, out: Path, workers: int) -> tuple[list[_Job], int]:
    """The chunks still to run, and how many runs are already done."""
    jobs, done = [], 0
    world = study.world()
    for arm in study.arms:
        runs, fingerprint = study.arm_runs(arm), _arm_fingerprint(study, arm)
        nbins = expected_bins(study, arm)
        todo = [
            r for r in range(runs) if read_run(_run_path(out, arm, r), fingerprint, nbins) is None
        ]
        done += runs - len(todo)
        chunk = study.chunk_runs or auto_chunk_runs(runs, len(study.arms), workers)
        for start in range(0, len(todo), chunk):
            ids = todo[start : start + chunk]
            name = f"{ids[0]:04d}-{ids[-1]:04d}"
            request = ChunkRequest(
                arm=arm.name, kind=arm.kind, params=arm.params, run_ids=ids,
                seed=study.arm_seed(arm), minutes=study.arm_minutes(arm), world=world,
                work_dir=out / "work" / arm.slug / name, tb_dir=out / "tb" / arm.slug / name,
                threads=1, task=study.task,
            )
            jobs.append(_Job(arm, ids, request))
    # Longest first (estimated), so that the last chunks to start are short ones and the
    # workers finish close together; ties keep the config's order.
    jobs.sort(key=lambda job: -relative_cost(job.arm.kind, job.arm.params)
              * len(job.run_ids) * job.request.minutes)
    return jobs, done


def run_study(
    study: StudySpec, out: Path, workers: int | None = None, progress: bool = True
) -> list[dict[str, Any]]:
    """Run every unfinished run of every arm, then write the tables and the figure.

    Returns:
        The summary rows (one per arm).
    """
    out.mkdir(parents=True, exist_ok=True)
    _check_or_store_config(study, out)
    workers = workers or os.cpu_count() or 1
    jobs, done = plan_jobs(study, out, workers)
    total_runs = sum(study.arm_runs(a) for a in study.arms)
    total = sum(study.arm_runs(a) * study.arm_minutes(a) for a in study.arms)
    finished = sum(
        study.arm_minutes(a) * (study.arm_runs(a) - sum(len(j.run_ids) for j in jobs if j.arm is a))
        for a in study.arms
    )
    print(f"study {study.name}: {len(study.arms)} arms, {total_runs} runs, {done} done, "
          f"{len(jobs)} chunks to run on {workers} workers -> {out}")
    failures = _execute(jobs, out, study, workers, progress, total, finished)
    rows = write_summary(study, out)
    _print_outputs(study, out, rows)
    if failures:
        for key, error in failures:
            print(f"chunk {key} failed: {error}", file=sys.stderr)
        raise RuntimeError(f"{len(failures)} chunk(s) failed; rerun the command to retry them")
    return rows


def _execute(jobs: list[_Job], out: Path, study: StudySpec, workers: int, progress: bool,
             total: float, finished: float) -> list[tuple[str, str]]:
    from tqdm import tqdm

    failures: list[tuple[str, str]] = []
    if not jobs:
        return failures
    bar = tqdm(total=round(total, 2), initial=round(finished, 2), unit="run-min",
               disable=not progress, desc=study.name,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} game run-min "
               "[{elapsed}<{remaining}]")
    minutes = {job.key: 0.0 for job in jobs}

    def refresh() -> None:
        bar.n = round(finished + sum(minutes[j.key] * len(j.run_ids) for j in jobs), 2)
        bar.refresh()

    if workers <= 1:
        for job in jobs:
            job.request.progress = lambda m, key=job.key: (minutes.__setitem__(key, m), refresh())
            _store_chunk(job, run_chunk(job.request), out, study)
        bar.close()
        return failures
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    # A plain queue handed to the workers at start (no manager process that could outlive a
    # killed study).
    queue = context.Queue()
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(jobs)), mp_context=context, initializer=_init_worker,
        initargs=(queue,),
    )
    try:
        futures = {pool.submit(_worker, job.request, job.key): job for job in jobs}
        while futures:
            ready, _ = wait(futures, timeout=0.5, return_when=FIRST_COMPLETED)
            while True:
                try:
                    key, value = queue.get_nowait()
                except queue_module.Empty:
                    break
                minutes[key] = value
            for future in ready:
                job = futures.pop(future)
                try:
                    result = future.result()
                except Exception as error:
                    failures.append((job.key, f"{type(error).__name__}: {error}"))
                    continue
                minutes[job.key] = job.request.minutes
                _store_chunk(job, result, out, study)
            refresh()
    except KeyboardInterrupt:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        queue.close()
        bar.close()
    return failures


def _store_chunk(job: _Job, result: ArmResult, out: Path, study: StudySpec) -> None:
    nbins = expected_bins(study, job.arm)
    if result.rewards.shape != (len(job.run_ids), nbins):
        raise RuntimeError(
            f"arm {job.arm.name!r} returned rewards {result.rewards.shape}, expected "
            f"{(len(job.run_ids), nbins)}"
        )
    meta = {
        "version": RUN_FILE_VERSION,
        "fingerprint": _arm_fingerprint(study, job.arm),
        "arm": job.arm.name,
        "chunk": job.key,
        "chunk_runs": len(job.run_ids),
        "agent_steps_per_second": result.agent_steps_per_second,
        "chunk_wall_seconds": result.wall_seconds,
        "written": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    for i, run in enumerate(job.run_ids):
        metrics = {name: float(values[i]) for name, values in result.metrics.items()}
        write_run(
            _run_path(out, job.arm, run),
            result.rewards[i],
            {**meta, "run": run, "metrics": metrics},
            None if result.green is None else result.green[i],
            None if result.red is None else result.red[i],
        )


def _check_or_store_config(study: StudySpec, out: Path) -> None:
    path = out / "study.json"
    resolved = study.resolved()
    if path.exists():
        stored = json.loads(path.read_text())
        changes = describe_changes(stored, resolved)
        if changes:
            raise ConfigError(
                f"{out} holds a study with another config; changed:\n  " + "\n  ".join(changes)
                + "\nuse another --out folder, or restore the config"
            )
        return
    tmp = path.with_name(".study.json.tmp")
    tmp.write_text(json.dumps(resolved, indent=2, sort_keys=True))
    os.replace(tmp, path)


# ---------------------------------------------------------------------- tables and figure
def load_arm_runs(study: StudySpec, out: Path, arm: ArmSpec) -> list[dict[str, Any]]:
    """The finished runs of an arm (valid files only), in run order."""
    fingerprint, nbins = _arm_fingerprint(study, arm), expected_bins(study, arm)
    runs = []
    for run in range(study.arm_runs(arm)):
        data = read_run(_run_path(out, arm, run), fingerprint, nbins)
        if data is not None:
            runs.append(data)
    return runs


def write_summary(
    study: StudySpec, out: Path, runs_by_arm: dict[str, list[dict[str, Any]]] | None = None
) -> list[dict[str, Any]]:
    """Write summary.csv, summary.md and proficiency.png from the saved runs.

    ``runs_by_arm`` (arm name -> :func:`load_arm_runs`) saves reading the files again.
    """
    from neorl_torch.plots import plot_proficiency

    rows, curves = [], {}
    for arm in study.arms:
        runs = (runs_by_arm[arm.name] if runs_by_arm is not None
                else load_arm_runs(study, out, arm))
        row = {"arm": arm.name, "kind": arm.kind, "runs": len(runs),
               "runs_planned": study.arm_runs(arm), "minutes": study.arm_minutes(arm)}
        if runs:
            rewards = np.stack([r["rewards"] for r in runs])
            curves[f"{arm.name}"] = rewards
            summary = summarize(rewards, BIN_SECONDS)
            chunks = {r["meta"]["chunk"]: r["meta"] for r in runs}
            row.update(
                final_proficiency=summary.final_mean,
                interval95=summary.final_half_width,
                minutes_to_90=summary.minutes_to_fraction,
                agent_steps_per_s=float(
                    np.mean([m["agent_steps_per_second"] for m in chunks.values()])
                ),
                wall_seconds=float(sum(m["chunk_wall_seconds"] for m in chunks.values())),
            )
            for name in sorted({k for r in runs for k in r["meta"].get("metrics", {})}):
                values = np.array([r["meta"]["metrics"].get(name, np.nan) for r in runs], float)
                values = values[np.isfinite(values)]
                if values.size:
                    interval = mean_interval(values)
                    row[name] = interval.mean
                    row[f"{name}_interval95"] = interval.half_width
        rows.append(row)
    _write_text(out / "summary.csv", _csv(rows))
    _write_text(out / "summary.md", _markdown(study, rows))
    if curves:
        plot_proficiency(curves, BIN_SECONDS, out / "proficiency.png", title=study.name)
    return rows


_COLUMNS = ("arm", "kind", "runs", "minutes", "final_proficiency", "interval95", "minutes_to_90",
            "agent_steps_per_s", "wall_seconds")


def _csv(rows: list[dict[str, Any]]) -> str:
    extra = sorted({k for row in rows for k in row if k not in _COLUMNS and k != "runs_planned"})
    columns = [*_COLUMNS, *extra]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row.get(k, "") for k in columns})
    return buffer.getvalue()


def _markdown(study: StudySpec, rows: list[dict[str, Any]]) -> str:
    lines = [
        f"# {study.name}",
        "",
        study.description.strip() if study.description else "",
        "",
        "| arm | runs | game min | final R/s (last 10 %) | 95 % interval | min to 90 % "
        "| agent-steps/s | wall s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    extra = sorted({k for row in rows for k in row if k.endswith("_interval95")})
    extra = [k[: -len("_interval95")] for k in extra]
    if extra:
        lines[4] = lines[4] + "".join(f" {name} (mean ± 95 %) |" for name in extra)
        lines[5] = lines[5] + "---:|" * len(extra)
    for row in rows:
        if "final_proficiency" not in row:
            lines.append(f"| {row['arm']} | 0/{row['runs_planned']} | {row['minutes']:g} "
                         "| | | | | |")
            continue
        runs = f"{row['runs']}" + ("" if row["runs"] == row["runs_planned"]
                                   else f"/{row['runs_planned']}")
        lines.append(
            f"| {row['arm']} | {runs} | {row['minutes']:g} | {row['final_proficiency']:.3f} | "
            f"± {row['interval95']:.3f} | {row['minutes_to_90']:.2f} | "
            f"{row['agent_steps_per_s']:,.0f} | {row['wall_seconds']:,.0f} |"
            + "".join(
                f" {row[name]:.2f} ± {row[name + '_interval95']:.2f} |" if name in row else " |"
                for name in extra
            )
        )
    lines += ["", "Final proficiency: mean over runs of each run's reward rate over the last 10 % "
              "of its game time; interval: 95 % Student-t over runs; min to 90 %: game minutes "
              "until the smoothed mean curve first reaches 90 % of the final proficiency; "
              "agent-steps/s: per worker process (env step + action + learning).", ""]
    return "\n".join(lines)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _print_outputs(study: StudySpec, out: Path, rows: list[dict[str, Any]]) -> None:
    print((out / "summary.md").read_text())
    print(f"table:  {out / 'summary.md'}  {out / 'summary.csv'}")
    print(f"figure: {out / 'proficiency.png'}")
    print(f"logs:   tensorboard --logdir {out / 'tb'}")


# ---------------------------------------------------------------------- CLI glue
def run_study_command(args: argparse.Namespace) -> int:
    """``neorl-torch study``."""
    study = load_study(args.config, {"runs": args.runs, "minutes": args.minutes})
    out = Path(args.out) if args.out else Path("results") / study.name
    run_study(study, out, workers=args.workers, progress=not args.no_progress)
    return 0


def plot_command(args: argparse.Namespace) -> int:
    """``neorl-torch plot <folder>``: redraw from saved runs."""
    out = Path(args.folder)
    path = out / "study.json"
    if not path.exists():
        raise ConfigError(f"{out} holds no study.json; is it a study output folder?")
    data = json.loads(path.read_text())
    arms = [ArmSpec(**arm) for arm in data.pop("arms")]
    study = StudySpec(arms=arms, **data)
    windows = [parse_window(text) for text in getattr(args, "window", None) or []]
    runs_by_arm = {arm.name: load_arm_runs(study, out, arm) for arm in study.arms}
    # Bad windows fail before anything is written.
    table = window_table(study, runs_by_arm, windows) if windows else None
    rows = write_summary(study, out, runs_by_arm)
    _print_outputs(study, out, rows)
    if table is not None:
        _write_text(out / "windows.md", table)
        print(table)
        print(f"windows: {out / 'windows.md'}")
    return 0


def parse_window(text: str) -> tuple[float, float]:
    """``"10-15"`` -> ``(10.0, 15.0)`` game minutes; a ConfigError names a malformed window."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*-\s*(\d+(?:\.\d+)?)\s*", str(text))
    if match is None or float(match[1]) >= float(match[2]):
        raise ConfigError(
            f"--window must be START-END in game minutes with START < END (e.g. 10-15), "
            f"got {text!r}"
        )
    return float(match[1]), float(match[2])


def window_table(study: StudySpec, runs_by_arm: dict[str, list[dict[str, Any]]],
                 windows: list[tuple[float, float]]) -> str:
    """Markdown table: per arm, mean R/s over each game-minute window with its 95 % interval.

    ``runs_by_arm`` maps each arm's name to its finished runs (:func:`load_arm_runs`).

    An arm shorter than a window gets "-" in that cell (its minutes are in the table); a window
    past every arm's end is a ConfigError. An arm with no finished run is listed with 0 runs.
    """
    longest = max(study.arm_minutes(arm) for arm in study.arms)
    for start, end in windows:
        if end > longest:
            raise ConfigError(
                f"--window {start:g}-{end:g} ends after every arm of {study.name} (the longest "
                f"runs {longest:g} game minutes)"
            )
    head = "| arm | runs | game min |" + "".join(f" minutes {a:g}-{b:g} |" for a, b in windows)
    lines = [f"# {study.name}: mean R/s per game-minute window", "", head,
             "|---|---:|---:|" + "---:|" * len(windows)]
    for arm in study.arms:
        runs = runs_by_arm[arm.name]
        minutes = study.arm_minutes(arm)
        if not runs:
            lines.append(f"| {arm.name} | 0 | {minutes:g} |" + " |" * len(windows))
            continue
        rates = reward_rate(np.stack([r["rewards"] for r in runs]), BIN_SECONDS)
        cells = []
        for start, end in windows:
            if end > minutes:
                cells.append("-")
                continue
            interval = mean_interval(window_rate(rates, start, end, BIN_SECONDS))
            half = "" if math.isnan(interval.half_width) else f" ± {interval.half_width:.3f}"
            cells.append(f"{interval.mean:.3f}{half}")
        lines.append(f"| {arm.name} | {len(runs)} | {minutes:g} |"
                     + "".join(f" {c} |" for c in cells))
    lines += ["", "Per run, the mean reward rate over the window's 0.2 s bins; then the mean "
              "over runs with a 95 % Student-t interval.", ""]
    return "\n".join(lines)
