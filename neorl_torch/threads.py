"""Thread-pool sizes of the numerical libraries, for processes that share the cores.

Importing this module loads nothing but ``os``, so a worker process can call
:func:`single_thread_libraries` before numba, OpenMP or MKL have started their pools (they read
these variables once, when they start).
"""

from __future__ import annotations

import os

#: The variables that size numba's, OpenMP's and MKL's thread pools.
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_thread_libraries() -> None:
    """Size numba's, OpenMP's and MKL's thread pools to one thread; call before they start."""
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
