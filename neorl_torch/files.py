"""Writing a file atomically: a temporary file beside it, flushed to disk, then a rename.

A reader never sees a half-written file, and a failure (a full disk, a read-only folder) leaves
no temporary file behind and names the file that was being written, not its temporary name.
"""

from __future__ import annotations

import os
from pathlib import Path


def write_atomically(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path.

    Raises:
        OSError: naming ``path`` (with the cause, e.g. "No space left on device"); the
            temporary file is removed first.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as error:
        tmp.unlink(missing_ok=True)
        raise OSError(error.errno, error.strerror, str(path)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def refused_pickle_detail(error: Exception) -> str:
    """What a file torch's weights-only unpickler refused asked to build, for an error message.

    torch's message names the refused global on a line with "Unsupported ..." and ends with the
    advice to load with ``weights_only=False``, which would run the file's code: only that
    global is kept (at most 120 characters), never the advice.
    """
    detail = next((line.strip() for line in str(error).splitlines() if "nsupported" in line), "")
    return detail.split(" was not an allowed global")[0].rstrip(".")[:120] or "not plain tensors"
