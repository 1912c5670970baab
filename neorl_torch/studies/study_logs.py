"""A study's logs for people: one TensorBoard (CSV, W&B) run per study run, one per arm.

The chunks of a study write no log files: they keep their logs in memory
(:class:`~neorl_torch.train.logs.MemoryLogger`) and hand them back with their results. The study
driver writes the logs, with the study's ``logger``, under ``tb/`` (``csv_logs/``, ``wandb/``):

- ``<arm>/run_0003``: run 3 of the arm, written when its run file is written, from the run file's
  data (the proficiency and catch curves) and its chunk's in-memory logs (the learner's figures,
  the value maps). A run done again (a resume, a damaged file) replaces its folder whole: a
  run's logs are what its final run produced, once, however it was chunked.
- ``<arm>/mean``: the mean over the arm's runs with its 95 % band, the paper's smoothed curve, and
  the arm's HParams row (its parameters; final proficiency, IQM, time to 90 %); rewritten every
  time the study ends (a resume too).
- ``study``: the study's figures as images, and the HParams experiment (every arm's parameters
  and the three metrics), rewritten as the study ends.

The x axis (TensorBoard's "step") is **game seconds** since the agents were created, for every
arm and tag, except ``trials/escape_latency_s`` (the water maze), whose x is the trial number.

Tags of a run (every arm kind; docs/tensorboard.md):

- ``charts/proficiency``: reward per game second (R/s) over the last ``log_window_seconds``
  (30 s by default) of game time, one point per game second from the first whole window on
  (t = 30 s). The run files keep the 0.2 s bins.
- ``charts/green_per_s``, ``charts/red_per_s``: catches per game second over the same window (on
  the water maze green are the platform reaches, red are 0).
- the learner's figures, from its chunk (the chunk's mean over its runs, one point per game
  second): ``losses/...`` (neoRL's and DQN's |TD error|), ``charts/epsilon``,
  ``charts/learner_reward_per_s``, ``time/agent_steps_per_s``.
- ``trials/escape_latency_s``: the water maze's latency of each trial (x: trial number).
- ``value_map``: images of the learned value over the arena, for the first
  :data:`~neorl_torch.train.trainer.VALUE_MAP_RUNS` runs of a neoRL arm.

The mean run adds ``charts/proficiency_low95`` and ``charts/proficiency_high95`` (the 95 %
Student-t interval over runs of the windowed curves) and ``charts/proficiency_smoothed`` (the
study figure's Butterworth low-pass of the mean 0.2 s bins), and the HParams metrics
``hparams/final_proficiency``, ``hparams/iqm_final_proficiency``, ``hparams/minutes_to_90``.

Beside each run's log files, ``series.npz`` keeps what a rewrite needs and the run file cannot
give (the learner's figures, the value maps as PNG bytes) and which run file the logs were made
from; no pickle.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.studies.stats import interquartile_mean
from neorl_torch.train.logs import LOG_FOLDERS, RunLogger
from neorl_torch.train.metrics import (
    BIN_SECONDS,
    butterworth_smooth,
    mean_interval,
    reward_rate,
    summarize,
)

#: Game seconds between two logged points: the x axis is whole game seconds.
POINT_SECONDS = 1
#: Tags the driver computes from the run file (a chunk's own points of these are dropped).
CHART_TAGS = ("charts/proficiency", "charts/green_per_s", "charts/red_per_s")
#: The HParams metrics of an arm's mean run.
HPARAM_METRICS = ("hparams/final_proficiency", "hparams/iqm_final_proficiency",
                  "hparams/minutes_to_90")
#: Version of ``series.npz``'s format; a file of another is not read.
SERIES_VERSION = 1
#: Version of the logs made from a run's data and ``series.npz`` (their tags, their windows);
#: when the study ends, a run whose logs another version made is written again.
LOGS_VERSION = 1
SERIES_FILE = "series.npz"
MEAN_RUN = "mean"
STUDY_RUN = "study"


def run_log_name(run: int) -> str:
    """The log folder (TensorBoard run) name of study run ``run``: ``run_0003``."""
    return f"run_{run:04d}"


# ---------------------------------------------------------------------- series
def sliding_rate(counts: np.ndarray, interval_seconds: float, window_seconds: float,
                 point_seconds: float = POINT_SECONDS) -> tuple[np.ndarray, np.ndarray]:
    """Rate per game second over a sliding window, at every whole ``point_seconds``.

    Args:
        counts (array, [R, n]): what happened in each of n consecutive intervals (reward per 0.2 s
            bin, catches per collector batch).
        interval_seconds (float): game seconds per interval.
        window_seconds (float): the window; a point at t averages the intervals that end in
            (t - window, t]. The first point is the first whole window (t = window): shorter
            ones at the start would swing with every catch. A run shorter than the window has
            one point, its whole length.
        point_seconds (float): game seconds between points.

    Returns:
        (seconds [P] int64, rates [R, P] float64): the points' game time and the rates per second.
        A point averages whole intervals: its rate is their sum over their total length.
    """
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.shape[-1] * interval_seconds
    window_seconds = min(window_seconds, math.floor(total / point_seconds + 1e-9) * point_seconds)
    first = math.ceil(window_seconds / point_seconds - 1e-9) * point_seconds
    seconds = np.arange(max(first, point_seconds), total + 1e-9, point_seconds)
    cumulative = np.concatenate([np.zeros((*counts.shape[:-1], 1)), counts.cumsum(-1)], -1)
    end = np.floor(seconds / interval_seconds + 1e-9).astype(np.int64)
    start = np.maximum(0, np.floor((seconds - window_seconds) / interval_seconds + 1e-9)
                       ).astype(np.int64)
    keep = end > start
    seconds, start, end = seconds[keep], start[keep], end[keep]
    rates = (cumulative[..., end] - cumulative[..., start]) / ((end - start) * interval_seconds)
    return np.rint(seconds).astype(np.int64), rates


def lag1_autocorrelation(values: np.ndarray) -> float:
    """Lag-1 autocorrelation of a series (1 for a smooth curve, about 0 for white noise)."""
    x = np.asarray(values, dtype=np.float64) - np.mean(values)
    return float(np.dot(x[:-1], x[1:]) / np.dot(x, x))


@dataclass
class RunData:
    """One run's data as its run file holds it.

    Attributes:
        rewards (ndarray, [nbins]): reward per 0.2 s bin.
        green, red (ndarray, [nbatches] or None): catches per collector batch.
        trials (ndarray or None): the water maze's latency of each trial (s).
    """

    rewards: np.ndarray
    green: np.ndarray | None = None
    red: np.ndarray | None = None
    trials: np.ndarray | None = None

    @classmethod
    def as_stored(cls, rewards: Any, green: Any = None, red: Any = None,
                  trials: Any = None) -> RunData:
        """The data rounded as a run file stores it (float32 rewards, int32 catches)."""
        return cls(np.asarray(rewards, np.float32).astype(np.float64),
                   None if green is None else np.asarray(green, np.int32),
                   None if red is None else np.asarray(red, np.int32),
                   None if trials is None else np.asarray(trials, np.float64))

    def digest(self) -> str:
        """SHA-256 of the arrays (which run file a log was made from)."""
        sha = hashlib.sha256(np.asarray(self.rewards, np.float32).tobytes())
        for array in (self.green, self.red):
            sha.update(b"-" if array is None else np.asarray(array, np.int32).tobytes())
        return sha.hexdigest()

    def charts(self, window_seconds: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The chart tags at every game second: (seconds [P], tag -> values [P])."""
        seconds, proficiency = sliding_rate(self.rewards[None], BIN_SECONDS, window_seconds)
        charts = {"charts/proficiency": proficiency[0]}
        total = self.rewards.shape[0] * BIN_SECONDS
        for tag, counts in (("charts/green_per_s", self.green), ("charts/red_per_s", self.red)):
            if counts is None or counts.shape[0] == 0:
                continue
            at, rates = sliding_rate(counts[None], total / counts.shape[0], window_seconds)
            charts[tag] = _on(seconds, at, rates[0])
        return seconds, charts


def _on(seconds: np.ndarray, at: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` (at game seconds ``at``) on the grid ``seconds``, NaN where there is none."""
    out = np.full(seconds.shape, np.nan)
    index = np.searchsorted(seconds, at)
    inside = (index < seconds.size) & (seconds[np.minimum(index, seconds.size - 1)] == at)
    out[index[inside]] = values[inside]
    return out


@dataclass
class ChunkLogs:
    """What one run takes from its chunk's in-memory logs.

    Attributes:
        seconds (ndarray, [P] int64): game seconds of the learner's points.
        values (dict[str, ndarray [P]]): the learner's figures (not :data:`CHART_TAGS`), the
            mean of the chunk's points within each game second.
        images (list of (tag, game second, PNG bytes)): this run's images (its value maps).
    """

    seconds: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    values: dict[str, np.ndarray] = field(default_factory=dict)
    images: list[tuple[str, int, bytes]] = field(default_factory=list)

    def shown(self, window_seconds: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The points as logged: (seconds [P], tag -> values [P], NaN where none).

        Rates per second (``..._per_s``: the learner's reward) are averaged over the sliding
        window, as the charts are (each point is the mean rate of one game second); the rest
        (losses, epsilon, agent-steps per second) are shown as they are.
        """
        values = dict(self.values)
        if not np.array_equal(self.seconds, np.arange(1, self.seconds.size + 1)):
            return self.seconds, values  # not one point per second: shown as they are
        for tag, series in self.values.items():
            if tag.endswith("_per_s") and not tag.startswith("time/"):
                at, rates = sliding_rate(series[None], 1.0, window_seconds)
                values[tag] = _on(self.seconds, at, rates[0])
        return self.seconds, values


def chunk_logs(records: list[Any] | None, run: int, steps_per_second: float) -> ChunkLogs:
    """The part of a chunk's :class:`~neorl_torch.train.logs.MemoryLogger` records for ``run``.

    Scalars (the chunk's mean over its runs, at game steps) are averaged into whole game seconds:
    a point at t holds the chunk's points in (t - 1, t]. Images tagged ``<name>/run<r>`` go to
    run r, as ``<name>``.
    """
    sums: dict[str, dict[int, list[float]]] = {}
    images = []
    for record in records or []:
        if record[0] == "scalars":
            second = math.ceil(record[2] / steps_per_second / POINT_SECONDS - 1e-9)
            for tag, value in record[1].items():
                if tag not in CHART_TAGS and math.isfinite(value):
                    sums.setdefault(tag, {}).setdefault(second, []).append(value)
        elif record[0] == "image":
            name, _, owner = record[1].rpartition("/run")
            if name and owner == str(run):
                second = round(record[3] / steps_per_second)
                images.append((name, int(second), _png(record[2])))
    seconds = np.array(sorted({s for by_second in sums.values() for s in by_second}), np.int64)
    values = {}
    for tag, by_second in sums.items():
        values[tag] = np.array([np.mean(by_second[s]) if s in by_second else np.nan
                                for s in seconds])
    return ChunkLogs(seconds, values, images)


def _png(image: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.asarray(image, np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def _unpng(data: bytes) -> np.ndarray:
    from PIL import Image

    with Image.open(io.BytesIO(data)) as image:
        return np.asarray(image.convert("RGB"))


# ---------------------------------------------------------------------- series.npz
def write_series(folder: Path, logs: ChunkLogs, source: str, window: float) -> None:
    """Keep a run's learner figures, images and provenance in ``folder/series.npz``."""
    tags = sorted(logs.values)
    meta = {"version": SERIES_VERSION, "logs_version": LOGS_VERSION, "source": source,
            "window_seconds": float(window),
            "tags": tags, "images": [[tag, second] for tag, second, _ in logs.images]}
    arrays = {"meta": np.array(json.dumps(meta)), "seconds": logs.seconds.astype(np.int64),
              "values": np.array([logs.values[t] for t in tags], np.float64).reshape(
                  len(tags), logs.seconds.size)}
    for i, (_, _, data) in enumerate(logs.images):
        arrays[f"image_{i}"] = np.frombuffer(data, np.uint8)
    np.savez(folder / SERIES_FILE, **arrays)


def read_series(folder: Path) -> tuple[dict[str, Any], ChunkLogs] | None:
    """``series.npz`` of a run's log folder: (meta, logs), or None if missing or not sound."""
    path = folder / SERIES_FILE
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            seconds = np.asarray(data["seconds"], np.int64)
            values = np.asarray(data["values"], np.float64)
            tags = [str(t) for t in meta["tags"]]
            if meta.get("version") != SERIES_VERSION or values.shape != (len(tags), seconds.size):
                return None
            images = [(str(tag), int(second), data[f"image_{i}"].tobytes())
                      for i, (tag, second) in enumerate(meta["images"])]
    except Exception:  # missing, damaged or not ours: the logs are made again from the run file
        return None
    return meta, ChunkLogs(seconds, dict(zip(tags, values, strict=True)), images)


# ---------------------------------------------------------------------- writing
def _log_folder(out: Path, logger: str) -> Path:
    return out / LOG_FOLDERS[logger]


def _write_folder(target: Path, logger: str, write: Any) -> None:
    """Write one log folder whole with ``write(RunLogger)``, replacing any folder there.

    TensorBoard and CSV logs are written into a temporary folder outside the log tree and
    renamed into place, so a reader (and a rerun after a kill) sees the old folder or the new
    one, never a mix; W&B's service writes its file after the run is closed, so a W&B folder is
    removed first and written in place.
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    if logger == "wandb":
        if target.exists():
            shutil.rmtree(target)
        _write_with(target, logger, write)
        return
    # Beside the log tree, not in it: TensorBoard would show a half-written folder as a run.
    tmp = _root_of(target).parent / ".logs-tmp" / (
        f"{os.getpid()}-{target.parent.name}-{target.name}")
    if tmp.exists():
        shutil.rmtree(tmp)
    _write_with(tmp, logger, write)
    old = tmp.with_name(tmp.name + ".old")
    if target.exists():
        os.replace(target, old)
    os.replace(tmp, target)
    if old.exists():
        shutil.rmtree(old)
    with contextlib.suppress(OSError):
        tmp.parent.rmdir()


def _root_of(target: Path) -> Path:
    """The log tree's root (``tb``, ``csv_logs``, ``wandb``) above ``target``."""
    for parent in target.parents:
        if parent.name in LOG_FOLDERS.values():
            return parent
    raise ValueError(f"{target} is not under a log folder ({sorted(LOG_FOLDERS.values())})")


def _write_with(folder: Path, logger: str, write: Any) -> None:
    log = RunLogger(logger, folder)
    try:
        write(log)
    finally:
        log.close()


def _write_points(log: RunLogger, seconds: np.ndarray, values: dict[str, np.ndarray]) -> None:
    for p, second in enumerate(seconds):
        log.scalars({tag: series[p] for tag, series in values.items()}, int(second))


def write_run_log(out: Path, logger: str, window: float, arm_slug: str, run: int,
                  data: RunData, logs: ChunkLogs) -> None:
    """Write run ``run``'s log folder (``tb/<arm>/run_0003``) whole, and its ``series.npz``."""
    target = _log_folder(out, logger) / arm_slug / run_log_name(run)

    def write(log: RunLogger) -> None:
        seconds, charts = data.charts(window)
        _write_points(log, seconds, charts)
        _write_points(log, *logs.shown(window))
        if data.trials is not None:
            for trial, latency in enumerate(data.trials, start=1):
                log.scalars({"trials/escape_latency_s": latency}, trial)
        for tag, second, png in logs.images:
            log.image(tag, _unpng(png), second)
        write_series(log.log_dir, logs, data.digest(), window)

    _write_folder(target, logger, write)


def check_log_folder(out: Path, logger: str) -> None:
    """Raise ConfigError when the study's log folder cannot be one (a file is in its place)."""
    from neorl_torch.config import ConfigError

    for path in (_log_folder(out, logger), out / ".logs-tmp"):
        if path.exists() and not path.is_dir():
            raise ConfigError(
                f"{path} is a file, where the study writes its {logger} logs; move it away"
            )


def write_chunk_run_logs(out: Path, study: Any, arm: Any, run_ids: list[int], result: Any
                         ) -> None:
    """Write the log folder of every run of a finished chunk (the driver, as it stores it).

    The run files are written first and are what counts: a log that cannot be written (a full
    disk) is reported, and :func:`write_study_logs` tries again when the study ends.
    """
    steps_per_second = study.world().steps_per_second
    for i, run in enumerate(run_ids):
        data = RunData.as_stored(
            result.rewards[i], None if result.green is None else result.green[i],
            None if result.red is None else result.red[i],
            None if result.trials is None else result.trials[i])
        try:
            write_run_log(out, study.logger, study.log_window_seconds, arm.slug, run, data,
                          chunk_logs(result.logs, run, steps_per_second))
        except OSError as error:
            print(f"neorl-torch: the logs of {arm.name!r} run {run} were not written ({error});"
                  f" its run file is; the study tries again as it ends", file=sys.stderr)


# ---------------------------------------------------------------------- the study's end
def arm_hparams(study: Any, arm: Any) -> dict[str, Any]:
    """An arm's HParams: its name, kind, grid, runs, minutes and parameters (``agent.alpha``)."""
    from neorl_torch.train.logs import flat_hparams

    values = {"arm": arm.name, "kind": arm.kind, "runs": study.arm_runs(arm),
              "minutes": study.arm_minutes(arm)}
    if arm.grid_of:
        values["grid"] = arm.grid_of
    # true / false as text: TensorBoard shows a bool as the number 1 or 0.
    values.update({key: str(value).lower() if isinstance(value, bool) else value
                   for key, value in flat_hparams(arm.params).items()})
    return values


def arm_metrics(rewards: np.ndarray) -> dict[str, float]:
    """The HParams metrics of an arm's runs' 0.2 s bins [R, nbins]."""
    summary = summarize(rewards, BIN_SECONDS)
    rates = reward_rate(rewards, BIN_SECONDS)
    tail = max(1, math.ceil(round(0.1 * rates.shape[1], 9)))
    return {"hparams/final_proficiency": summary.final_mean,
            "hparams/iqm_final_proficiency": interquartile_mean(rates[:, -tail:].mean(axis=1)),
            "hparams/minutes_to_90": summary.minutes_to_fraction}


def write_study_logs(study: Any, out: Path) -> None:
    """At the study's end: bring every run's logs up to date, write each arm's mean and the study.

    A run's log folder made from another run file, with another window or missing (a study
    killed between the two writes, a folder from an older version) is made again from the run
    file and what its ``series.npz`` kept.
    """
    from neorl_torch.studies.report import load_arm_runs

    logger, window = study.logger, study.log_window_seconds
    root = _log_folder(out, logger)
    experiment: dict[str, Any] = {}
    for arm in study.arms:
        runs = load_arm_runs(study, out, arm)
        if not runs:
            continue
        series = []
        for stored in runs:
            run = int(stored["meta"]["run"])
            trials = stored["meta"].get("trials")
            data = RunData.as_stored(stored["rewards"], stored["green"], stored["red"], trials)
            kept = read_series(root / arm.slug / run_log_name(run))
            meta, logs = kept if kept is not None else ({}, ChunkLogs())
            if meta.get("source") != data.digest():
                logs = ChunkLogs()  # the learner's figures of another run file: not this run's
            if kept is None or meta.get("source") != data.digest() \
                    or meta.get("window_seconds") != float(window) \
                    or meta.get("logs_version") != LOGS_VERSION:
                write_run_log(out, logger, window, arm.slug, run, data, logs)
            series.append((data, logs))
        values = arm_hparams(study, arm)
        experiment.update(values)
        _write_mean(root / arm.slug / MEAN_RUN, logger, window, series, values)
    _write_study_run(root / STUDY_RUN, logger, out, experiment)
    # What a killed study left half-written (every run's logs are whole again by now).
    shutil.rmtree(out / ".logs-tmp", ignore_errors=True)


def _write_mean(target: Path, logger: str, window: float,
                series: list[tuple[RunData, ChunkLogs]], hparams: dict[str, Any]) -> None:
    rewards = np.stack([data.rewards for data, _ in series])
    charts = [data.charts(window) for data, _ in series]
    seconds = charts[0][0]
    values = {}
    for tag in CHART_TAGS:
        if all(tag in c for _, c in charts):
            values[tag] = np.nanmean([c[tag] for _, c in charts], axis=0)
    proficiency = np.array([c["charts/proficiency"] for _, c in charts])
    if len(series) > 1:
        mean, half = mean_interval(proficiency)
        values["charts/proficiency_low95"] = mean - half
        values["charts/proficiency_high95"] = mean + half
    smoothed = butterworth_smooth(reward_rate(rewards, BIN_SECONDS).mean(axis=0))
    # The smoothed curve at each point: its bin that ends at that game second.
    index = np.clip(np.rint(seconds / BIN_SECONDS).astype(np.int64) - 1, 0, smoothed.size - 1)
    values["charts/proficiency_smoothed"] = smoothed[index]
    shown = [logs.shown(window) for _, logs in series]
    learner_seconds = np.unique(np.concatenate([at for at, _ in shown]))
    learner = {}
    for tag in sorted({t for _, values in shown for t in values}):
        stacked = np.array([_on(learner_seconds, at, values[tag])
                            if tag in values else np.full(learner_seconds.shape, np.nan)
                            for at, values in shown])
        with np.errstate(all="ignore"), _quiet_nanmean():
            learner[tag] = np.nanmean(stacked, axis=0)
    metrics = arm_metrics(rewards)

    def write(log: RunLogger) -> None:
        _write_points(log, seconds, values)
        _write_points(log, learner_seconds, learner)
        log.hparams_session(hparams, metrics, int(seconds[-1]) if seconds.size else 0)

    _write_folder(target, logger, write)


@contextlib.contextmanager
def _quiet_nanmean() -> Any:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a second no run of the arm logged
        yield


def _write_study_run(target: Path, logger: str, out: Path, experiment: dict[str, Any]) -> None:
    """The study's figures as images, and the HParams experiment (every arm's parameters)."""
    from PIL import Image

    figures = [(f"figures/{path.stem}", path) for path in
               (out / "proficiency.png", out / "escape_latency.png") if path.is_file()]

    def write(log: RunLogger) -> None:
        if experiment:
            log.hparams_experiment(experiment, HPARAM_METRICS)
        for tag, path in figures:
            with Image.open(path) as image:
                log.image(tag, np.asarray(image.convert("RGB")), 0)

    _write_folder(target, logger, write)
