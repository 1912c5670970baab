"""Logs of training runs through torchrl's loggers: TensorBoard, CSV or W&B (offline).

A config picks the logger (``logger: tensorboard | csv | wandb``; TensorBoard by default). Every
trainer and arm logs through one face, :class:`RunLogger`:

- ``hyperparameters(values)``: once per run, flattened to ``section.key`` names; TensorBoard
  gets them through its HParams plugin (the HParams tab, linked to the ``charts/proficiency``
  curve), CSV as a text file (torchrl's ``log_hparams``), W&B as the run's config;
- ``scalars(metrics, step)``: scalar tags in slash namespaces against game steps;
- ``image(tag, image, step)``: an RGB image (the value maps, drawn with a colour bar).

Tags of a trainer's or chunk's own logs (``neorl-torch train``; x-axis: game steps since the
agents were created). A study's chunks keep theirs in memory, and the study writes one log run
per study run and per arm from them and its run files, with windowed curves against game seconds
(:mod:`neorl_torch.studies.study_logs`, docs/tensorboard.md):

- ``charts/proficiency``: reward per second of game time (R/s) in the logging interval (by
  default one 0.2 s bin), averaged over runs;
- ``charts/green_per_s``, ``charts/red_per_s``: catches per second, averaged over runs;
- ``losses/abs_td_error/<modality>``: mean |TD error| of the OVFs (neoRL) or of the Q-network;
- ``time/agent_steps_per_s``: agent-steps (env step + action + learning) per wall second;
- ``value_map/run<r>``: image of the desire-weighted value over the arena for a world snapshot.

Where the logs of a run may not be written where it runs (a worker on another machine), a
:class:`MemoryLogger` keeps the same calls as plain values (numbers, strings, numpy images);
the driver hands them to a real logger with :meth:`MemoryLogger.replay`.

Logging never touches what a run computes: the run files are the same with any logger or none.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

import numpy as np

#: The loggers a config may name.
LOGGERS = ("tensorboard", "csv", "wandb")
#: The folder each logger writes under, inside a run's or a study's output folder.
LOG_FOLDERS = {"tensorboard": "tb", "csv": "csv_logs", "wandb": "wandb"}
#: Scalar tags the HParams plugin shows beside the hyperparameters.
HPARAM_METRICS = ("charts/proficiency", "charts/green_per_s", "charts/red_per_s")


def check_logger(name: Any, where: str = "logger") -> str:
    """Raise ConfigError unless ``name`` is a known logger (and wandb is installed if named)."""
    from neorl_torch.config import ConfigError

    if name not in LOGGERS:
        raise ConfigError(f"{where} must be one of {list(LOGGERS)}, got {where}={name!r}")
    if name == "wandb":
        try:
            import wandb  # noqa: F401
        except ImportError:
            raise ConfigError(
                f"{where}='wandb' needs the wandb package (pip install 'neorl-torch[wandb]'); it "
                f"logs offline, under the output folder's wandb/; or use 'tensorboard' or 'csv'"
            ) from None
    return name


def flat_hparams(values: dict[str, Any], prefix: str = "") -> dict[str, int | float | str | bool]:
    """Nested config values as ``section.key`` -> int, float, str or bool (lists as text)."""
    flat: dict[str, int | float | str | bool] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flat_hparams(value, f"{name}."))
        elif isinstance(value, (bool, int, float, str)):
            flat[name] = value
        elif isinstance(value, (np.integer, np.floating)):
            flat[name] = value.item()
        else:
            flat[name] = str(value)
    return flat


class RunLogger:
    """One run's (or chunk's) logs through a torchrl logger.

    Args:
        kind (str): ``"tensorboard"``, ``"csv"`` or ``"wandb"``.
        log_dir (Path): the run's log folder (TensorBoard event files, CSV files, W&B run).
        purge_step (int, optional): when resuming, drop what the interrupted run logged at or
            after this step, so curves do not fold back (TensorBoard and CSV).
    """

    def __init__(self, kind: str, log_dir: str | Path, purge_step: int | None = None) -> None:
        check_logger(kind)
        self.kind = kind
        self.log_dir = Path(log_dir)
        self.log_dir.parent.mkdir(parents=True, exist_ok=True)
        name, parent = self.log_dir.name, str(self.log_dir.parent)
        if kind == "tensorboard":
            self.logger: Any = _tensorboard_logger(name, parent, purge_step)
        elif kind == "csv":
            from torchrl.record.loggers import CSVLogger

            if purge_step is not None:
                _purge_csv(self.log_dir / "scalars", purge_step)
            self.logger = CSVLogger(name, log_dir=parent)
        else:
            from torchrl.record.loggers import WandbLogger

            self.logger = WandbLogger(
                exp_name=name, save_dir=str(self.log_dir), offline=True, project="neorl-torch",
                log_env_packages=False,
            )

    def hyperparameters(self, values: dict[str, Any],
                        metrics: tuple[str, ...] = HPARAM_METRICS) -> None:
        """Write the hyperparameters once (TensorBoard: HParams plugin, linked to ``metrics``)."""
        flat = flat_hparams(values)
        if self.kind == "tensorboard":
            from torch.utils.tensorboard.summary import hparams

            writer = self.logger.experiment._get_file_writer()
            for summary in hparams(flat, dict.fromkeys(metrics, 0.0)):
                writer.add_summary(summary)
        else:
            self.logger.log_hparams(flat)

    def hparams_session(self, values: dict[str, Any], metrics: dict[str, float],
                        step: int) -> None:
        """One row of the HParams table: this run's ``values``, and ``metrics`` at ``step``.

        TensorBoard gets the session summaries only (the experiment, the columns, comes once
        per log tree: :meth:`hparams_experiment`) and the metrics as scalars, which the HParams
        plugin reads for the row; CSV and W&B get the values as hyperparameters and the metrics
        as scalars. Non-finite metrics are left out (an empty cell).
        """
        flat = flat_hparams(values)
        if self.kind == "tensorboard":
            from torch.utils.tensorboard.summary import hparams

            _, start, end = hparams(flat, dict.fromkeys(metrics, 0.0))
            writer = self.logger.experiment._get_file_writer()
            writer.add_summary(start)
            writer.add_summary(end)
        else:
            self.logger.log_hparams(flat)
        self.scalars(metrics, step)

    def hparams_experiment(self, values: dict[str, Any], metrics: tuple[str, ...]) -> None:
        """TensorBoard's HParams experiment: the columns (``values``' names) and ``metrics``.

        Written in one run of a log tree; the sessions (:meth:`hparams_session`) are the rows.
        Nothing for CSV and W&B, which have no such record.
        """
        if self.kind == "tensorboard":
            from torch.utils.tensorboard.summary import hparams

            experiment, _, _ = hparams(flat_hparams(values), dict.fromkeys(metrics, 0.0))
            self.logger.experiment._get_file_writer().add_summary(experiment)

    def scalars(self, metrics: dict[str, float], step: int) -> None:
        """Log every (tag, value) pair at ``step``; non-finite values are skipped.

        TensorBoard gets one event holding all of them (readers see the same scalars as from
        one event per tag, at a third of the cost: a chunk logs every 0.2 s of game time).
        """
        finite = {tag: float(value) for tag, value in metrics.items()
                  if np.isfinite(float(value))}
        if self.kind != "tensorboard":
            for tag, value in finite.items():
                self.logger.log_scalar(tag, value, step=step)
        elif finite:
            from tensorboard.compat.proto.summary_pb2 import Summary
            from torch.utils.tensorboard.summary import scalar

            values = [scalar(tag, value).value[0] for tag, value in finite.items()]
            self.logger.experiment._get_file_writer().add_summary(Summary(value=values), step)

    def image(self, tag: str, image: np.ndarray, step: int) -> None:
        """Log an RGB image [H, W, 3] uint8."""
        image = np.asarray(image, dtype=np.uint8)
        if self.kind == "tensorboard":
            self.logger.experiment.add_image(tag, image, step, dataformats="HWC")
        elif self.kind == "csv":
            from PIL import Image

            path = self.log_dir / "images" / tag / f"step_{step:09d}.png"
            path.parent.mkdir(parents=True, exist_ok=True)
            Image.fromarray(image).save(path)
        else:
            import wandb

            self.logger.experiment.log({tag: wandb.Image(image), "trainer/step": step})

    def close(self) -> None:
        """Flush and close."""
        if self.kind == "tensorboard":
            self.logger.experiment.flush()
            self.logger.experiment.close()
        elif self.kind == "csv":
            for handle in self.logger.experiment.files.values():
                handle.close()
            self.logger.experiment.files.clear()
        else:
            self.logger.experiment.finish()


class MemoryLogger:
    """The face of :class:`RunLogger`, kept in memory as plain values for another process.

    ``records`` holds ``("hparams", values, metrics)``, ``("scalars", metrics, step)`` and
    ``("image", tag, image, step)`` tuples (numbers, strings, numpy arrays), in call order;
    they pickle, so a worker can return them with its results.
    """

    def __init__(self) -> None:
        self.records: list[tuple[Any, ...]] = []

    def hyperparameters(self, values: dict[str, Any],
                        metrics: tuple[str, ...] = HPARAM_METRICS) -> None:
        """Keep the hyperparameters."""
        self.records.append(("hparams", flat_hparams(values), tuple(metrics)))

    def scalars(self, metrics: dict[str, float], step: int) -> None:
        """Keep the scalars of one step."""
        self.records.append(("scalars", {k: float(v) for k, v in metrics.items()}, int(step)))

    def image(self, tag: str, image: np.ndarray, step: int) -> None:
        """Keep an image."""
        self.records.append(("image", tag, np.asarray(image, dtype=np.uint8).copy(), int(step)))

    def close(self) -> None:
        """Nothing to flush."""

    def replay(self, logger: RunLogger | MemoryLogger) -> None:
        """Hand every record to ``logger``, in order."""
        for record in self.records:
            if record[0] == "hparams":
                logger.hyperparameters(record[1], record[2])
            elif record[0] == "scalars":
                logger.scalars(record[1], record[2])
            else:
                logger.image(record[1], record[2], record[3])


def make_logger(kind: str | None, log_dir: str | Path | None, purge_step: int | None = None
                ) -> RunLogger | None:
    """A :class:`RunLogger`, or None when ``log_dir`` is None (no logs)."""
    if log_dir is None:
        return None
    return RunLogger(kind or "tensorboard", log_dir, purge_step)


def _tensorboard_logger(name: str, parent: str, purge_step: int | None) -> Any:
    from torchrl.record.loggers import TensorboardLogger

    class _Logger(TensorboardLogger):
        """torchrl's TensorBoard logger with a purge step and a 30 s flush."""

        def _create_experiment(self) -> Any:
            from torch.utils.tensorboard import SummaryWriter

            return SummaryWriter(log_dir=os.path.join(self.log_dir, self.exp_name),
                                 purge_step=purge_step, flush_secs=30)

    return _Logger(name, log_dir=parent)


def _purge_csv(folder: Path, purge_step: int) -> None:
    """Drop the rows logged at or after ``purge_step`` from every scalar CSV under ``folder``."""
    if not folder.is_dir():
        return
    for path in folder.rglob("*.csv"):
        with path.open(newline="") as handle:
            rows = [row for row in csv.reader(handle) if row and int(float(row[0])) < purge_step]
        with path.open("w", newline="") as handle:
            csv.writer(handle).writerows(rows)


def read_csv_scalars(log_dir: str | Path) -> dict[str, list[tuple[int, float]]]:
    """The scalars a CSV logger wrote: tag -> [(step, value), ...] (for tests and people)."""
    root = Path(log_dir) / "scalars"
    out = {}
    for path in sorted(root.rglob("*.csv")):
        tag = path.relative_to(root).with_suffix("").as_posix()
        with path.open(newline="") as handle:
            out[tag] = [(int(float(s)), float(v)) for s, v in csv.reader(handle)]
    return out


def read_wandb_scalars(log_dir: str | Path, wait: float = 30.0
                       ) -> dict[str, list[tuple[int, float]]]:
    """The scalars an offline W&B logger wrote: tag -> [(step, value), ...] (for tests, people).

    Reads the run's ``.wandb`` file (wandb's own record format, through wandb's reader) under
    ``log_dir``; the step of a tag is torchrl's step metric of its namespace (``charts/step``
    for ``charts/proficiency``). wandb's service process writes the file after the run's
    ``finish()`` has returned: the reader waits up to ``wait`` seconds for the run's exit
    record, then reads what is there (a run cut short has none).

    Raises:
        FileNotFoundError: when ``log_dir`` holds no offline W&B run, or several.
    """
    import time

    runs = sorted(p for p in Path(log_dir).rglob("offline-run-*/*.wandb"))
    if len(runs) != 1:
        raise FileNotFoundError(
            f"{str(log_dir)!r} holds {len(runs)} offline W&B runs (run-*.wandb files); "
            f"expected one"
        )
    deadline = time.monotonic() + wait
    while True:
        rows, ended = _wandb_history(runs[0])
        if ended or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    out: dict[str, list[tuple[int, float]]] = {}
    for row in rows:
        for tag, value in row.items():
            if tag.startswith("_") or tag == "step" or tag.endswith("/step") \
                    or not isinstance(value, (int, float)) or isinstance(value, bool):
                continue
            prefix, sep, _ = tag.rpartition("/")
            step = row.get(f"{prefix}{sep}step", row.get("_step"))
            out.setdefault(tag, []).append((int(step), float(value)))
    return out


def _wandb_history(path: Path) -> tuple[list[dict[str, Any]], bool]:
    """The history rows of a ``.wandb`` file, and whether it holds the run's exit record."""
    import json

    from wandb.proto import wandb_internal_pb2
    from wandb.sdk.internal import datastore

    store = datastore.DataStore()
    rows, ended = [], False
    try:
        store.open_for_scan(str(path))
        while (data := store.scan_data()) is not None:
            record = wandb_internal_pb2.Record()
            record.ParseFromString(data)
            kind = record.WhichOneof("record_type")
            ended |= kind == "exit"
            if kind == "history":
                rows.append({item.key or item.nested_key[0]: json.loads(item.value_json)
                             for item in record.history.item
                             if item.key or len(item.nested_key) == 1})  # not an image's fields
    except Exception:  # wandb asserts on a header or record not written yet: read it later
        pass
    finally:
        store.close()
    return rows, ended
