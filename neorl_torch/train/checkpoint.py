"""Checkpoint files: a trainer's state as plain tensors and basic types, never pickled objects.

A checkpoint (``checkpoint.pt`` of a ``neorl-torch train`` folder, of a study's
``work/<arm>/<chunk>/``) is a :func:`torch.save` of a dict that
``torch.load(path, weights_only=True)`` reads, as agent files are: tensors, str, int, float,
bool, None, and lists, tuples and dicts of them. Numpy arrays of the state (the worlds' bodies,
the reward bins) are stored as ``{NDARRAY_TAG: tensor}`` (the same bytes) and come back as numpy
arrays of the same dtype. Reading never unpickles anything else: a file whose unpickling would
build other objects (a checkpoint of neorl-torch before :data:`CHECKPOINT_VERSION` 2, or a file
from anyone) is refused by torch's weights-only unpickler before any of its code runs, and
:class:`PickledCheckpointError` says what to do.

Beside each checkpoint, ``checkpoint.pt.sha256`` holds the SHA-256 of its bytes, so that a file
cut short or overwritten anywhere is told from a good one (torch.load checks no checksum: an
overwritten tensor loads with other values). It detects accidents only: whoever writes a file can
write its checksum too, which is why the reading itself must be safe. A checkpoint without a
checksum file is read unchecked. :func:`check_like` then holds the state's structure (keys,
types, dtypes, shapes) to what the reader builds itself, before any of it is used.
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch

from neorl_torch.config import CheckpointError, shown
from neorl_torch.files import refused_pickle_detail

#: File name of a trainer's checkpoint in its folder.
CHECKPOINT = "checkpoint.pt"
#: The checkpoint format this code writes and reads: 2 is plain tensors and types (version 1
#: files were pickled numpy arrays and are refused unread).
CHECKPOINT_VERSION = 2
#: Suffix of the checksum file beside a checkpoint.
CHECKSUM_SUFFIX = ".sha256"
#: Key of the one-entry dict that stands for a numpy array in a checkpoint file.
NDARRAY_TAG = "__ndarray__"


class PickledCheckpointError(CheckpointError):
    """A checkpoint holds pickled Python objects: it is refused, never unpickled."""


def checksum_path(path: Path) -> Path:
    """The checksum file beside checkpoint ``path``."""
    return path.with_name(path.name + CHECKSUM_SUFFIX)


def to_plain(value: Any) -> Any:
    """``value`` with numpy arrays as tagged tensors and numpy scalars as Python numbers."""
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            raise TypeError("a checkpoint cannot hold numpy arrays of Python objects")
        return {NDARRAY_TAG: torch.from_numpy(np.ascontiguousarray(value).copy())}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {key: to_plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(to_plain(item) for item in value)
    return value


def from_plain(value: Any) -> Any:
    """Undo :func:`to_plain`: tagged tensors become numpy arrays again."""
    if isinstance(value, dict):
        if len(value) == 1 and NDARRAY_TAG in value and torch.is_tensor(value[NDARRAY_TAG]):
            return value[NDARRAY_TAG].numpy()
        return {key: from_plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(from_plain(item) for item in value)
    return value


def write_checkpoint_file(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``path`` atomically, with its checksum file.

    The temp files are removed whatever fails (a full disk included).
    """
    path = Path(path)
    buffer = io.BytesIO()
    torch.save(to_plain(state), buffer)
    payload = buffer.getvalue()
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp_sum = checksum_path(tmp)
    try:
        for target, data in ((tmp, payload), (tmp_sum, hashlib.sha256(payload).hexdigest())):
            with open(target, "wb") as handle:
                handle.write(data if isinstance(data, bytes) else data.encode())
                handle.flush()
                os.fsync(handle.fileno())
        # Checksum first: a crash between the two renames leaves a pair that does not match,
        # which reads as damaged (and a study redoes the chunk) rather than as a good file.
        os.replace(tmp_sum, checksum_path(path))
        os.replace(tmp, path)
    except OSError as error:
        tmp.unlink(missing_ok=True)
        tmp_sum.unlink(missing_ok=True)
        raise OSError(error.errno, error.strerror, str(path)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        tmp_sum.unlink(missing_ok=True)
        raise


def _advice(path: Path) -> str:
    if path.parent.parent.parent.name == "work":  # OUT/work/<arm>/<chunk>/checkpoint.pt
        return f"delete {path.parent} to start that chunk's runs over"
    return "delete it, or rerun with --fresh to start over"


def read_checkpoint_file(path: Path) -> dict[str, Any]:
    """The state in a checkpoint file, read with ``torch.load(..., weights_only=True)`` only.

    Raises:
        PickledCheckpointError: the file holds pickled objects (an older checkpoint, or a file
            from elsewhere); nothing of it was run.
        CheckpointError: naming the file, when it cannot be read, does not match its checksum,
            does not load, or holds no checkpoint of this version.
    """
    path = Path(path)
    if path.exists() and not path.is_file() and not path.is_dir():  # never read a device
        raise CheckpointError(f"checkpoint {path} cannot be read: it is not a regular file (a "
                              f"device or a pipe); {_advice(path)}")
    try:
        raw = path.read_bytes()
        checksum = checksum_path(path)
        expected = checksum.read_text().strip() if checksum.is_file() else None
    except (OSError, UnicodeDecodeError) as error:
        cause = getattr(error, "strerror", None) or str(error)
        raise CheckpointError(f"checkpoint {path} cannot be read: {cause}") from None
    if expected is not None and hashlib.sha256(raw).hexdigest() != expected:
        raise CheckpointError(
            f"checkpoint {path} is damaged: its bytes do not match {checksum.name} "
            f"({len(raw)} bytes; cut short or overwritten)"
        )
    try:
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        raise PickledCheckpointError(
            f"checkpoint {path} holds pickled Python objects ({refused_pickle_detail(error)}): "
            f"it is not opened, since unpickling it could run any code; it is a checkpoint of "
            f"an older neorl-torch or a file from elsewhere: {_advice(path)}"
        ) from None
    except Exception as error:
        cause = str(error).strip().splitlines()[0][:120] if str(error).strip() else ""
        raise CheckpointError(
            f"checkpoint {path} is damaged: it does not load ({type(error).__name__}"
            f"{': ' + cause if cause else ''})"
        ) from None
    if not isinstance(state, dict) or "version" not in state:
        raise CheckpointError(f"checkpoint {path} is damaged: it holds no neorl-torch state")
    if state["version"] != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format version {shown(state['version'])}; this "
            f"neorl-torch reads version {CHECKPOINT_VERSION}: {_advice(path)}"
        )
    return from_plain(state)


def check_like(path: Path, name: str, got: Any, template: Any, free_shape: bool = False) -> None:
    """Raise :class:`CheckpointError` unless ``got`` has the structure of ``template``.

    Dicts need the same keys, lists and tuples the same length, arrays and tensors the same
    dtype and shape (any shape with ``free_shape``) and finite values where they are floats;
    other leaves the same type (an int where the template has an int). ``template`` is what the
    reader builds for itself, so a checkpoint from another setup or edited by hand is refused
    before any of it is used.
    """
    def refuse(what: str) -> CheckpointError:
        return CheckpointError(f"checkpoint {path} does not fit this setup: {name} {what}; "
                               f"{_advice(path)}")

    if isinstance(template, dict):
        if not isinstance(got, dict) or sorted(map(str, got)) != sorted(map(str, template)):
            keys = sorted(map(str, got))[:8] if isinstance(got, dict) else type(got).__name__
            raise refuse(f"holds {keys}, expected keys {sorted(map(str, template))[:8]}")
        for key, value in template.items():
            check_like(path, f"{name}.{key}", got[key], value, free_shape)
        return
    if isinstance(template, (list, tuple)):
        if not isinstance(got, (list, tuple)) or len(got) != len(template):
            size = len(got) if isinstance(got, (list, tuple)) else type(got).__name__
            raise refuse(f"holds {size}, expected a list of {len(template)}")
        for i, (item, want) in enumerate(zip(got, template, strict=True)):
            check_like(path, f"{name}[{i}]", item, want, free_shape)
        return
    if isinstance(template, (np.ndarray, torch.Tensor)):
        if type(got) is not type(template) or got.dtype != template.dtype \
                or (not free_shape and tuple(got.shape) != tuple(template.shape)):
            described = (f"{got.dtype} {list(got.shape)}" if hasattr(got, "dtype")
                         else type(got).__name__)
            raise refuse(f"is {described}, expected {template.dtype} {list(template.shape)}")
        values = torch.as_tensor(got)
        if values.is_floating_point() and not bool(torch.isfinite(values).all()):
            raise refuse("holds NaN or infinite values")
        return
    if isinstance(template, bool) or template is None:
        if type(got) is not type(template):
            raise refuse(f"is {shown(got)}, expected a {type(template).__name__}")
        return
    if type(got) is not type(template):
        raise refuse(f"is {shown(got)}, expected a {type(template).__name__}")


def refuse_pickled_checkpoints(paths: list[Path]) -> None:
    """Raise :class:`PickledCheckpointError` for the first of ``paths`` that holds pickles.

    A study calls it before its first chunk, so that a hostile or older chunk checkpoint stops
    the study with what to do, rather than failing inside a chunk (other damage is left to the
    chunk, which sets the file aside and redoes its runs).
    """
    for path in paths:
        if path.is_file():
            try:
                read_checkpoint_file(path)
            except PickledCheckpointError:
                raise
            except CheckpointError:
                pass
