"""Comparison studies: every arm of a config, many independent runs each, resumable.

``neorl-torch study configs/<study>.yaml`` runs each arm for its runs and game minutes in worker
processes (both cores busy), chunk by chunk (a chunk is a batch of runs of one arm, simulated
together). Everything lands under one output folder:

- ``study.json``: the resolved config. Running again with a changed config for the same folder is
  refused, with a message saying what changed.
- ``runs/<arm>/run_0007.npz``: one file per finished run (reward per 0.2 s bin, catches, meta),
  written atomically as its chunk ends. A rerun skips the runs that are done; a corrupt or partial
  file is detected and its run is done again. Ctrl-C leaves every finished run intact.
- ``work/<arm>/<chunk>/``: checkpoints of chunks in progress (neoRL arms resume from them);
  removed once every run of the study is written (``--keep-work`` keeps them).
- ``tb/<arm>/run_0007/``, ``tb/<arm>/mean/``, ``tb/study/``: TensorBoard logs, one run per study
  run and one per arm, written by this driver (``csv_logs/`` or ``wandb/`` with ``logger: csv``
  or ``wandb``; :mod:`neorl_torch.studies.study_logs`, docs/tensorboard.md).
- ``agents/<arm>/run_0007.pt``: with ``save_agents: true``, what each run of a learning arm
  (neoRL, DQN, linear Q) knew at its end (docs/agent-files.md), for ``neorl-torch eval`` and
  ``neorl-torch watch``.
- ``summary.csv``, ``summary.md`` and ``proficiency.png``: per arm, final proficiency with a 95 %
  interval over runs, its IQM with a stratified-bootstrap interval, time to 90 % of it,
  agent-steps per second; the figure in the paper's style. ``improvement.csv`` and
  ``statistics.png``: probabilities of improvement, performance profiles and sample-efficiency
  curves (docs/statistics.md).

``neorl-torch plot <folder>`` redraws the figure and the tables from the saved runs alone.
"""


from __future__ import annotations

import argparse
import contextlib
import heapq
import json
import os
import queue as queue_module
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from neorl_torch.code_paths import code_path
from neorl_torch.config import ConfigError, require_device
from neorl_torch.files import write_atomically
from neorl_torch.studies.arms import chunk_cost, run_chunk
from neorl_torch.studies.eta import StudyEta, estimate_line
from neorl_torch.studies.report import print_outputs, write_summary
from neorl_torch.studies.runs import (
    RUN_FILE_VERSION,
    agent_config,
    agent_file_ok,
    agent_path,
    arm_fingerprint,
    expected_bins,
    read_run,
    run_path,
    stored_study,
    write_run,
)
from neorl_torch.studies.spec import ArmSpec, StudySpec, describe_changes, load_study
from neorl_torch.studies.study_logs import (
    check_log_folder,
    write_chunk_run_logs,
    write_study_logs,
)
from neorl_torch.studies.worker import init_worker, run_in_worker
from neorl_torch.train.checkpoint import CHECKPOINT, refuse_pickled_checkpoints
from neorl_torch.train.chunks import ArmResult, ChunkRequest, ChunksFailedError
from neorl_torch.train.logs import LOG_FOLDERS

#: CPU seconds a chunk costs once (its process's setup: the env, the kernels' caches), in the
#: chunk plan's estimates.
CHUNK_START_SECONDS = 1.0


# ---------------------------------------------------------------------- running
@dataclass
class _Job:
    arm: ArmSpec
    run_ids: list[int]
    request: ChunkRequest

    @property
    def key(self) -> str:
        return f"{self.arm.slug}/{self.run_ids[0]:04d}-{self.run_ids[-1]:04d}"


def plan_chunk_runs(study: StudySpec, workers: int) -> dict[str, int]:
    """Runs per chunk of each arm, when the config leaves ``chunk_runs`` at 0.

    Chunks of many runs are cheaper per run (a step's fixed cost is shared) and chunks of few
    keep every worker busy; each kind's :class:`~neorl_torch.studies.arms.ChunkCost` says how
    much each matters. The plan minimises the estimated wall time (the chunks started costliest
    first on ``workers`` workers), then the CPU time: from the best plan that gives every arm
    the same size (or its kind's largest), each arm in turn takes its own best size, until no
    arm's choice changes; ties go to fewer chunks.
    The runs of every kind on WaterWorld (neoRL, DQN, linear Q, random and chase) are the same
    bits however they are chunked (DQN since its gradient steps are a compiled pass per run,
    :mod:`~neorl_torch.baselines.dqn_step`; a test holds a run alone to the same run in a
    chunk). A fixed ``chunk_runs`` in the config fixes the chunks all the same.

    Returns:
        arm name -> runs per chunk.
    """
    workers = max(workers, 1)
    arms = [(study.arm_runs(a), study.arm_minutes(a), chunk_cost(a.kind, a.params))
            for a in study.arms]

    def chunk_seconds(index: int, size: int) -> list[float]:
        runs, minutes, cost = arms[index]
        full, rest = divmod(runs, size)
        sizes = [size] * full + ([rest] if rest else [])
        return [CHUNK_START_SECONDS + cost.seconds(n, minutes) for n in sizes]

    def estimate(sizes: list[int]) -> tuple[float, float]:
        seconds = [t for index, size in enumerate(sizes) for t in chunk_seconds(index, size)]
        return round(longest_first_makespan(seconds, workers), 6), sum(seconds)

    # Start from the best plan with one size for every arm (or its kind's largest, if smaller),
    # then let each arm in turn pick its own, until none changes.
    uniform = [[min(size, cost.max_runs, runs) for runs, _, cost in arms]
               for size in range(max(runs for runs, _, _ in arms), 0, -1)]
    sizes = min(uniform, key=lambda plan: (*estimate(plan), -sum(plan)))
    for _ in range(10):  # a handful of rounds settle it; the bound only guards against cycles
        changed = False
        for index, (runs, _, cost) in enumerate(arms):
            best = min(range(min(runs, cost.max_runs), 0, -1), key=lambda size: (*estimate(
                [*sizes[:index], size, *sizes[index + 1:]]), -size))
            if best != sizes[index]:
                sizes[index], changed = best, True
        if not changed:
            break
    return {arm.name: size for arm, size in zip(study.arms, sizes, strict=True)}


def longest_first_makespan(seconds: list[float], workers: int) -> float:
    """Wall time of tasks of these durations, started costliest first on ``workers`` workers."""
    finish = [0.0] * workers
    for duration in sorted(seconds, reverse=True):
        heapq.heappush(finish, heapq.heappop(finish) + duration)
    return max(finish)


#: Study options that do not change any run's results: a study may be resumed with others.
RUN_OPTIONS = ("save_agents", "save_replay", "logger", "log_window_seconds")


def plan_jobs(study: StudySpec, out: Path, workers: int, device: str | None = None,
              report: bool = False) -> tuple[list[_Job], int]:
    """The chunks still to run, and how many runs are already done.

    With ``report``, each run file or agent file that is there but damaged (or written for
    another config) is named on stderr, as its run is done again.

    With ``save_agents``, a run of a learning arm is done only when its agent file is there too
    (and fits the arm's config). ``device`` is handed to the chunks (DQN, neoRL's torch backend).
    """
    jobs, done = [], 0
    world = study.world()
    chunk_plan = plan_chunk_runs(study, workers)
    for arm in study.arms:
        runs, fingerprint = study.arm_runs(arm), arm_fingerprint(study, arm)
        nbins = expected_bins(study, arm)
        expected = agent_config(study, arm) if study.save_agents else None
        for r in range(runs):
            path = run_path(out, arm, r)
            if path.exists() and not path.is_file():
                raise ConfigError(
                    f"{path} is not a file, where arm {arm.name!r} keeps run {r}; move it away"
                )
        todo = []
        for r in range(runs):
            run_ok = read_run(run_path(out, arm, r), fingerprint, nbins) is not None
            if run_ok and agent_file_ok(out, arm, r, expected):
                continue
            todo.append(r)
            redo = run_path(out, arm, r) if not run_ok else agent_path(out, arm, r)
            if report and redo.exists():
                print(f"{redo} is damaged or from another config: run {r} of arm {arm.name!r} "
                      f"is done again", file=sys.stderr)
        done += runs - len(todo)
        chunk = study.chunk_runs or chunk_plan[arm.name]
        for start in range(0, len(todo), chunk):
            ids = todo[start : start + chunk]
            name = f"{ids[0]:04d}-{ids[-1]:04d}"
            request = ChunkRequest(
                arm=arm.name, kind=arm.kind, params=arm.params, run_ids=ids,
                seed=study.arm_seed(arm), minutes=study.arm_minutes(arm), world=world,
                work_dir=out / "work" / arm.slug / name,
                # The chunk keeps its logs in memory; the driver writes them per run
                # (study_logs), so they do not depend on the chunking.
                keep_logs=True,
                threads=1, task=study.task, logger=study.logger,
                save_agents=expected is not None, device=device,
                save_replay=study.save_replay and expected is not None,
            )
            jobs.append(_Job(arm, ids, request))
    # Longest first (estimated), so that the last chunks to start are short ones and the
    # workers finish close together; ties keep the config's order.
    jobs.sort(key=lambda job: -chunk_cost(job.arm.kind, job.arm.params).seconds(
        len(job.run_ids), job.request.minutes))
    return jobs, done


def estimated_wall_seconds(jobs: list[_Job], workers: int) -> float:
    """Estimated wall time of these chunks on ``workers`` workers, in seconds.

    Each chunk's CPU seconds from its kind's :class:`~neorl_torch.studies.arms.ChunkCost`
    (measured on a quiet 2-core machine, one thread a chunk), started costliest first.
    """
    seconds = [seconds for seconds, _ in chunk_estimates(jobs).values()]
    return longest_first_makespan(seconds, max(workers, 1)) if seconds else 0.0


def chunk_estimates(jobs: list[_Job]) -> dict[str, tuple[float, float]]:
    """Chunk key -> (estimated CPU seconds, game minutes per run), as the ETA weighs progress."""
    return {job.key: (CHUNK_START_SECONDS + chunk_cost(job.arm.kind, job.arm.params).seconds(
        len(job.run_ids), job.request.minutes), job.request.minutes) for job in jobs}


def _load() -> tuple[float | None, int | None]:
    """The 1-minute load average and the core count (None where the system gives none)."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        load = None
    return load, os.cpu_count()


def run_study(
    study: StudySpec, out: Path, workers: int | None = None, progress: bool = True,
    ray: Any = None, device: str | None = None, keep_work: bool = False,
) -> list[dict[str, Any]]:
    """Run every unfinished run of every arm, then write the tables and the figure.

    Args:
        study: the study.
        out: its output folder.
        workers: worker processes (default: CPU cores); with ``ray`` and no address, the CPUs
            of the local Ray instance.
        progress: show the progress bar.
        ray (RayOptions, optional): run the chunks as Ray tasks
            (:mod:`neorl_torch.studies.ray_backend`) instead of in local worker processes.
        device (str, optional): torch device of the DQN and neoRL torch-backend chunks.
        keep_work (bool): keep ``work/`` (the chunk checkpoints) when every run is written; by
            default it is removed then, as nothing reads it again.

    Returns:
        The summary rows (one per arm).
    """
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ConfigError(f"--workers must be an integer >= 1, got --workers {workers!r}")
    if device is not None:
        require_device("--device", device)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; the study needs a folder")
    for folder in (LOG_FOLDERS[study.logger], "runs", "work", "agents"):
        for path in (out / folder, *(out / folder / arm.slug for arm in study.arms)):
            if path.exists() and not path.is_dir():
                raise ConfigError(f"{path} is a file, where the study keeps a folder of its "
                                  f"{folder}/; move it away")
    out.mkdir(parents=True, exist_ok=True)
    with _study_lock(out):
        return _run_locked(study, out, workers, progress, ray, device, keep_work)


def _run_locked(study: StudySpec, out: Path, workers: int | None, progress: bool, ray: Any,
                device: str | None, keep_work: bool) -> list[dict[str, Any]]:
    """:func:`run_study` once it holds the output folder's lock."""
    _check_or_store_config(study, out)
    check_log_folder(out, study.logger)
    with contextlib.ExitStack() as stack:
        cluster = None
        if ray is not None:
            from neorl_torch.studies import ray_backend

            cluster = stack.enter_context(ray_backend.connect(ray, workers))
            workers = cluster.cpus
        workers = workers or os.cpu_count() or 1
        jobs, done = plan_jobs(study, out, workers, device, report=True)
        refuse_pickled_checkpoints([job.request.work_dir / CHECKPOINT for job in jobs
                                    if job.request.work_dir is not None])
        total_runs = sum(study.arm_runs(a) for a in study.arms)
        total = sum(study.arm_runs(a) * study.arm_minutes(a) for a in study.arms)
        finished = sum(
            study.arm_minutes(a)
            * (study.arm_runs(a) - sum(len(j.run_ids) for j in jobs if j.arm is a))
            for a in study.arms
        )
        where = f"{workers} Ray CPUs" if cluster is not None else f"{workers} workers"
        estimate = f" ({estimate_line(estimated_wall_seconds(jobs, workers), workers, *_load())})" \
            if jobs else ""
        print(f"study {study.name}: {len(study.arms)} arms, {total_runs} runs, {done} done, "
              f"{len(jobs)} chunks to run on {where}{estimate} -> {out}")
        failures = _execute(jobs, out, study, workers, progress, total, finished, cluster, ray)
    if not failures and not keep_work:
        _remove_work(study, out, workers, device)
    rows = write_summary(study, out)
    write_study_logs(study, out)
    print_outputs(study, out, rows)
    if failures:
        for key, error in failures:
            print(f"chunk {key} failed: {error}", file=sys.stderr)
        full = all("No space left on device" in error for _, error in failures)
        raise ChunksFailedError(
            f"{len(failures)} chunk(s) failed" + (" (the disk is full)" if full else "")
            + "; the runs of every other chunk are saved: "
            + ("free some space and " if full else "") + "rerun the command to retry them")
    return rows


#: The lock file a running study holds in its output folder.
LOCK_FILE = ".study.lock"


@contextlib.contextmanager
def _study_lock(out: Path) -> Any:
    """Hold ``out/.study.lock`` while the study runs; a second study on ``out`` is refused.

    An advisory ``flock``: the system drops it when the process ends, however it ends, so a
    killed study never leaves a stale lock behind.
    """
    try:
        import fcntl
    except ImportError:  # not on POSIX: no lock
        yield
        return
    handle = open(out / LOCK_FILE, "a+")  # held for the whole study
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.seek(0)
            holder = handle.read().strip() or "?"
            raise ConfigError(
                f"another neorl-torch study (process {holder}) is running on {out} (it holds "
                f"{out / LOCK_FILE}); wait for it to end, or use another --out"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        yield
    finally:
        handle.close()


def _remove_work(study: StudySpec, out: Path, workers: int, device: str | None) -> None:
    """Remove ``out/work`` once every run of the study is written.

    Every run means its run file and, with ``save_agents``, its agent file, sound and of this
    config (:func:`plan_jobs` has nothing left to run). The chunk checkpoints in ``work/`` are
    read only to resume a chunk, so none is needed then; while any run is missing or damaged
    they are kept. Damaged checkpoints set aside (``checkpoint.pt.damaged``) stay, for people.
    """
    work = out / "work"
    if not work.is_dir() or plan_jobs(study, out, workers, device)[0]:
        return
    size, kept = 0, 0
    for path in sorted(work.rglob("*"), key=lambda p: len(p.parts), reverse=True):
        if path.is_dir() and not path.is_symlink():
            with contextlib.suppress(OSError):  # not empty: it holds a damaged checkpoint
                path.rmdir()
        elif path.name.endswith(".damaged"):
            kept += 1
        else:
            size += path.stat().st_size if path.is_file() else 0
            path.unlink()
    with contextlib.suppress(OSError):
        work.rmdir()
    aside = f"; kept {kept} damaged checkpoint(s) set aside there" if kept else ""
    print(f"removed the chunk checkpoints in {work} ({size / 1e6:.1f} MB), not needed once "
          f"every run is written (--keep-work keeps them; save_agents: true saves the "
          f"agents){aside}")


def _execute(jobs: list[_Job], out: Path, study: StudySpec, workers: int, progress: bool,
             total: float, finished: float, cluster: Any = None,
             ray: Any = None) -> list[tuple[str, str]]:
    from tqdm import tqdm

    failures: list[tuple[str, str]] = []
    if not jobs:
        return failures
    # The bar counts game run-minutes; its ETA is StudyEta's (tqdm's own would weigh a minute of
    # every arm alike), the quiet-core estimate until the chunks report, then the measured rate.
    bar = tqdm(total=round(total, 2), initial=round(finished, 2), unit="run-min",
               disable=not progress, desc=study.name,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} game run-min "
               "[{elapsed}{postfix}]")
    minutes = {job.key: 0.0 for job in jobs}
    eta = StudyEta(chunk_estimates(jobs), workers, estimated_wall_seconds(jobs, workers),
                   time.monotonic())

    def refresh() -> None:
        bar.n = round(finished + sum(minutes[j.key] * len(j.run_ids) for j in jobs), 2)
        bar.set_postfix_str(eta.text(minutes, time.monotonic()), refresh=False)
        bar.refresh()

    refresh()

    if cluster is not None:
        from neorl_torch.studies.arms import runner
        from neorl_torch.studies.ray_backend import execute

        def store(job: _Job, result: ArmResult) -> None:
            _store_chunk(job, result, out, study)

        runners = {job.request.kind: runner(job.request.kind) for job in jobs}
        try:
            return execute(jobs, cluster, ray, runners, minutes, refresh, store)
        finally:
            bar.close()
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
        max_workers=min(workers, len(jobs)), mp_context=context, initializer=init_worker,
        initargs=(queue,),
    )
    try:
        futures = {pool.submit(run_in_worker, job.request, job.key): job for job in jobs}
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
        "fingerprint": arm_fingerprint(study, job.arm),
        "arm": job.arm.name,
        "chunk": job.key,
        "chunk_runs": len(job.run_ids),
        "agent_steps_per_second": result.agent_steps_per_second,
        "chunk_wall_seconds": result.wall_seconds,
        "written": time.strftime("%Y-%m-%dT%H:%M:%S"),
        # the math libraries' code paths (the workers inherit this process's environment)
        "code_path": code_path(),
    }
    if result.reference_code:  # what ran its reference code, not its compiled twin, and why
        meta["reference_code"] = list(result.reference_code)
    for i, run in enumerate(job.run_ids):
        metrics = {name: float(values[i]) for name, values in result.metrics.items()}
        extra = {} if result.trials is None else {"trials": result.trials[i].tolist()}
        write_run(
            run_path(out, job.arm, run),
            result.rewards[i],
            {**meta, "run": run, "metrics": metrics, **extra},
            None if result.green is None else result.green[i],
            None if result.red is None else result.red[i],
        )
    if result.agents is not None:
        from neorl_torch.train.agent_file import write_agent_file

        for run, payload in zip(job.run_ids, result.agents, strict=True):
            write_agent_file(agent_path(out, job.arm, run), payload)
    write_chunk_run_logs(out, study, job.arm, job.run_ids, result)


def _check_or_store_config(study: StudySpec, out: Path) -> None:
    path = out / "study.json"
    resolved = study.resolved()
    if path.exists():
        # With the defaults of fields newer than the stored study.json (checked like a config).
        stored = json.loads(json.dumps(stored_study(out).resolved()))
        # Options that cannot change a run's results may differ from the stored ones.
        # The config through JSON too, as stored: a tuple (the maze's platform_position) reads
        # back as a list and is the same config.
        current = json.loads(json.dumps(resolved))
        changes = describe_changes(
            {k: v for k, v in stored.items() if k not in RUN_OPTIONS},
            {k: v for k, v in current.items() if k not in RUN_OPTIONS},
        )
        if changes:
            raise ConfigError(
                f"{out} holds a study with another config; changed:\n  " + "\n  ".join(changes)
                + "\nuse another --out folder, or restore the config"
            )
        return
    write_atomically(path, json.dumps(resolved, indent=2, sort_keys=True).encode())


# ---------------------------------------------------------------------- CLI glue
def study_kinds(study: StudySpec) -> list[str]:
    """The kinds the study's arms name (import paths included)."""
    return sorted({arm.kind for arm in study.arms})


def run_study_command(args: argparse.Namespace) -> int:
    """``neorl-torch study``."""
    if getattr(args, "retries", 0) < 0:
        raise ConfigError(f"--retries must be an integer >= 0, got --retries {args.retries}")
    study = load_study(args.config, {"runs": args.runs, "minutes": args.minutes})
    out = Path(args.out) if args.out else Path("results") / study.name
    ray = None
    if getattr(args, "backend", "local") == "ray":
        from neorl_torch.studies.arms import registered_names
        from neorl_torch.studies.ray_backend import RayOptions, parse_chunk_cpus

        ray = RayOptions(address=args.address,
                         chunk_cpus=parse_chunk_cpus(
                             args.chunk_cpus, [*registered_names(), *study_kinds(study)]),
                         retries=args.retries)
    elif getattr(args, "address", None) or getattr(args, "chunk_cpus", None):
        raise ConfigError("--address and --chunk-cpus need --backend ray")
    run_study(study, out, workers=args.workers, progress=not args.no_progress, ray=ray,
              device=getattr(args, "device", None), keep_work=getattr(args, "keep_work", False))
    return 0
