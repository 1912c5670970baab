"""Thread-pool sizes of the numerical libraries, for processes that share the cores.

Importing this module loads nothing but ``os``, so a worker process can call
:func:`single_thread_libraries` before numba, OpenMP, MKL or OpenBLAS have started their pools
(they read these variables once, when they start).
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
