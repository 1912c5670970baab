"""Thread-pool sizes of the numerical libraries, for processes that share the cores.

Importing this module loads nothing but ``os``, so a worker process can call
:func:`single_thread_libraries` before numba, OpenMP, MKL or OpenBLAS have started their pools
(they read these variables once, when they start). Thread counts are process-wide state: the
entry points set them (:func:`use_threads`: a study's chunk entry, a baseline's script, the
trainer of a training config), never an algorithm.
"""

from __future__ import annotations

import os

#: The variables that size numba's, OpenMP's, MKL's and OpenBLAS's thread pools (OpenBLAS is
#: scipy's, whose matrix products the DQN baseline's compiled gradient step calls).
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                    "OPENBLAS_NUM_THREADS")


def single_thread_libraries() -> None:
    """Size the libraries' thread pools (:data:`THREAD_VARIABLES`) to one thread; call first."""
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"


def use_threads(threads: int) -> None:
    """Run torch's and numba's parallel loops on ``threads`` threads (numba: at most its pool).

    Imports torch (and numba where installed); call it where a process starts its work.
    """
    import torch

    torch.set_num_threads(threads)
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency; the torch code runs without
        return
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
