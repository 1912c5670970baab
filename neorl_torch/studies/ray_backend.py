"""The Ray backend of the study runner: chunks as Ray tasks, on a local instance or a cluster.

``neorl-torch study CONFIG --backend ray`` starts a local Ray instance with one CPU per core (or
``--workers N``); ``--address ADDR`` joins a running cluster instead (``ray start --head`` on one
machine, ``ray start --address HEAD:6379`` on the others, then the study command on the head).

Every chunk is one Ray task with one CPU (``--chunk-cpus KIND=N`` gives an arm kind more; the
chunk then also gets N threads). Workers need no shared filesystem: a task runs its chunk and
hands back the chunk's result (reward bins, catches, metrics, speed) with its logs kept in
memory (:class:`~neorl_torch.train.logs.MemoryLogger` records: scalars, images,
hyperparameters; the chunk writes no file on its machine). The driver writes the run files under
``runs/<arm>/`` and each run's logs with the study's logger (TensorBoard, CSV or W&B) under
``tb/<arm>/run_0007/`` (``csv_logs/``, ``wandb/``), exactly as the local backend does, so
resume works the same.

Faults: a task whose worker process (or machine) dies, or that raises, is retried by Ray
(``--retries``, default 3) from the start of its chunk; its runs are the same whichever machine
runs them (run r of an arm draws from (seed, r) only). A chunk that fails every retry is
reported by name; the study keeps every finished run and a rerun of the command retries it. A
driver killed mid-study loses only its chunks in flight (Ray ends the job's tasks with it); the
rerun resumes from the run files.

Ray is an optional extra: ``pip install 'neorl-torch[ray]'``. Importing this module does not
import Ray, torch or numba (only the standard library): a Ray worker imports it to run its first
chunk and must size numba's thread pool before numba starts (see :func:`run_chunk_task`);
:func:`import_ray` imports Ray, with a message naming the extra.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any


def _config_error(message: str) -> Exception:
    from neorl_torch.config import ConfigError  # imported late: it loads numba (see above)

    return ConfigError(message)

#: How to install the extra the backend needs.
RAY_EXTRA = "pip install 'neorl-torch[ray]'"
#: Retries of a failed chunk by default (Ray's own default for tasks).
DEFAULT_RETRIES = 3


def import_ray() -> Any:
    """The ``ray`` module; a ConfigError naming the extra when it is not installed."""
    try:
        import ray
    except ImportError:
        raise _config_error(
            f"--backend ray needs Ray, which is an optional extra of neorl-torch: {RAY_EXTRA}"
        ) from None
    return ray


@dataclass
class RayOptions:
    """How the study reaches Ray.

    Attributes:
        address (str, optional): a running cluster (``HEAD:6379``, ``auto`` or ``ray://HEAD:10001``);
            None starts a local instance (or uses the one this process already started).
        chunk_cpus (dict[str, float]): CPUs of one chunk per arm kind (1 for kinds not named).
        retries (int): how often Ray retries a chunk whose worker died or that raised.
        temp_dir (str, optional): the local instance's session folder (tests); ignored with
            ``address``.
    """

    address: str | None = None
    chunk_cpus: dict[str, float] = field(default_factory=dict)
    retries: int = DEFAULT_RETRIES
    temp_dir: str | None = None

    def cpus(self, kind: str) -> float:
        """CPUs of one chunk of an arm kind."""
        return float(self.chunk_cpus.get(kind, 1.0))


def parse_chunk_cpus(items: list[str] | None, kinds: Any) -> dict[str, float]:
    """``["dqn=2"]`` -> ``{"dqn": 2.0}``; a ConfigError names a malformed item or unknown kind."""
    out: dict[str, float] = {}
    for item in items or []:
        kind, _, value = str(item).partition("=")
        try:
            cpus = float(value)
        except ValueError:
            cpus = float("nan")
        if kind not in kinds or not cpus > 0:
            raise _config_error(
                f"--chunk-cpus must be KIND=N with KIND one of {sorted(kinds)} and N > 0, "
                f"got {item!r}"
            )
        out[kind] = cpus
    return out


@dataclass
class Cluster:
    """A connected Ray: its CPU count, and whether this study started it."""

    ray: Any
    cpus: int
    started: bool


@contextmanager
def connect(options: RayOptions, workers: int | None = None) -> Iterator[Cluster]:
    """Join ``options.address``, use a Ray this process already started, or start a local one.

    A local instance gets ``workers`` CPUs (default: the machine's cores) and is shut down at the
    end; a joined cluster or an instance started before is left running.
    """
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        if options.address:
            try:
                ray.init(address=options.address, log_to_driver=False)
            except ConnectionError as error:
                raise _config_error(
                    f"--address {options.address}: could not join the Ray cluster ({error}); "
                    f"is `ray start --head` running there, and with token authentication, "
                    f"are RAY_AUTH_MODE=token and the cluster's token (RAY_AUTH_TOKEN, or "
                    f"~/.ray/auth_token) set here too?"
                ) from None
        else:
            ray.init(
                num_cpus=workers or os.cpu_count() or 1, include_dashboard=False,
                log_to_driver=False, _temp_dir=options.temp_dir,
            )
        started = True
    try:
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if cpus < 1:
            raise _config_error(f"the Ray cluster at {options.address or 'local'} has no CPUs")
        yield Cluster(ray, cpus, started)
    finally:
        if started:
            ray.shutdown()


class _Progress:
    """Game minutes done per chunk, reported by the tasks (a Ray actor on the driver's node)."""

    def __init__(self) -> None:
        self.minutes: dict[str, float] = {}

    def report(self, key: str, minutes: float) -> None:
        self.minutes[key] = minutes

    def read(self) -> dict[str, float]:
        return dict(self.minutes)


def run_chunk_task(payload: bytes, threads: int, key: str, progress: Any) -> Any:
    """Run one chunk in a Ray worker; return its ArmResult, its logs in ``ArmResult.logs``.

    Args:
        payload (bytes): the pickled (ChunkRequest, runner) pair, the runner being the arm
            kind's run function from the driver's registry. The driver pickles it and this
            function unpickles it after sizing the thread pools, since unpickling imports the
            runner's module and with it numba. The request's folders are the driver's: the
            chunk writes none of them (no checkpoints: a retried chunk starts over; its logs
            kept in memory when the study logs, for the driver to write).
        threads (int): threads of the chunk (its CPUs).
        key (str): the chunk's name, for progress reports.
        progress (ActorHandle, optional): where to report game minutes done.
    """
    if "numba" not in sys.modules:
        # A new worker: size the pools before numba, OpenMP and MKL start them (they read these
        # once; numba refuses a later change). A reused worker keeps its pools, and the runner
        # sets torch's and numba's thread counts for its chunk within them.
        for name in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[name] = str(max(1, threads))
    import pickle

    # The payload is this study's own driver's pickle of its request, handed over by Ray in
    # the cluster's object store; no file or stranger's bytes come this way.
    request, runner = pickle.loads(payload)
    report = None
    if progress is not None:
        def report(minutes: float) -> None:
            progress.report.remote(key, minutes)
    request = dataclasses.replace(request, work_dir=None,
                                  keep_logs=request.keep_logs or request.tb_dir is not None,
                                  tb_dir=None, progress=report)
    return runner(request)


def describe_failure(error: BaseException) -> str:
    """One line for a chunk that failed every retry (a RayTaskError's cause, not its traceback)."""
    cause = getattr(error, "cause", None)
    if isinstance(cause, BaseException):
        error = cause
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0] if text else ''}"


def execute(
    jobs: list[Any],
    cluster: Cluster,
    options: RayOptions,
    runners: dict[str, Callable[[Any], Any]],
    minutes: dict[str, float],
    refresh: Callable[[], None],
    store: Callable[[Any, Any], None],
) -> list[tuple[str, str]]:
    """Run the jobs as Ray tasks; store each chunk as it ends; return the failed ones.

    Args:
        jobs: the study's chunks (``key``, ``request``, ``arm``), costliest first.
        cluster: from :func:`connect`.
        options: CPUs per kind and retries.
        runners: arm kind -> its run function (the driver's registry, which the tasks follow).
        minutes: chunk key -> game minutes done, updated here for the progress bar.
        refresh: redraws the progress bar from ``minutes``.
        store: ``store(job, result)`` writes a finished chunk (its logs in ``result.logs``).

    Returns:
        (chunk key, error) of every chunk that failed all its retries.
    """
    ray = cluster.ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    here = ray.get_runtime_context().get_node_id()
    progress = ray.remote(num_cpus=0)(_Progress).options(
        scheduling_strategy=NodeAffinitySchedulingStrategy(here, soft=True)
    ).remote()
    import pickle

    task = ray.remote(run_chunk_task)
    pending: dict[Any, Any] = {}
    for job in jobs:
        cpus = options.cpus(job.request.kind)
        threads = max(1, round(cpus))
        request = dataclasses.replace(job.request, threads=threads, progress=None)
        ref = task.options(
            num_cpus=cpus, max_retries=options.retries, retry_exceptions=True,
            name=f"chunk {job.key}",
        ).remote(pickle.dumps((request, runners[job.request.kind])), threads, job.key, progress)
        pending[ref] = job
    failures: list[tuple[str, str]] = []
    reading = progress.read.remote()
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            done, _ = ray.wait([reading], timeout=0)
            if done:
                try:
                    for key, value in ray.get(reading).items():
                        if key in minutes:
                            minutes[key] = value
                except ray.exceptions.RayError:
                    pass  # progress is a courtesy; the results are what counts
                reading = progress.read.remote()
            for ref in ready:
                job = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as error:  # RayTaskError, WorkerCrashedError, ...
                    failures.append((job.key, f"after {options.retries + 1} attempts: "
                                     f"{describe_failure(error)}"))
                    continue
                minutes[job.key] = job.request.minutes
                store(job, result)
            refresh()
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        ray.kill(progress)
    return failures

