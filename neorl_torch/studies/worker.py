"""The study's worker processes: one thread per library, die with the study, report progress.

Importing this module loads nothing heavy (no torch, no numba), so a spawned worker sizes the
libraries' thread pools in :func:`init_worker` before any of them starts; the arm registry (and
with it torch) is imported only when the worker runs its first chunk.
"""

from __future__ import annotations

import os
import sys
from typing import TYPE_CHECKING, Any

from neorl_torch.threads import single_thread_libraries

if TYPE_CHECKING:  # importing the chunk types loads the envs, and with them numba
    from neorl_torch.train.chunks import ArmResult, ChunkRequest

#: The progress queue of a worker process (set by :func:`init_worker`).
_PROGRESS_QUEUE: Any = None


def init_worker(queue: Any = None) -> None:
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


def run_in_worker(request: ChunkRequest, key: str) -> ArmResult:
    """Run one chunk in a worker process, reporting progress through the worker's queue."""
    if _PROGRESS_QUEUE is not None:
        request.progress = lambda minutes: _PROGRESS_QUEUE.put((key, minutes))
    from neorl_torch.studies.arms import run_chunk

    return run_chunk(request)
