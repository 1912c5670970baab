"""The math libraries' code paths, pinned so that a run's bits do not depend on the CPU.

MKL, OpenBLAS, oneDNN and torch's own kernels each pick, when they load, code for the CPU they
run on (SSE, AVX2, AVX-512, the cache sizes), and these kernels sum floats in different orders:
on this project's AMD EPYC, ``MKL_CBWR=COMPATIBLE`` alone changed the DQN products' bits (and
with them the agents and run files), ``OPENBLAS_CORETYPE=Prescott`` the narrow products',
``ONEDNN_MAX_CPU_ISA=SSE41`` the convolutions', ``ATEN_CPU_CAPABILITY=default`` torch's
``randn`` and ``Adam`` (docs/reliability.md, "Bits across CPUs"). A result made on one machine
could not be redone on another.

:func:`pin_code_paths`, called when the package is imported (before torch, scipy and numpy's
libraries load, in a process that imports ``neorl_torch`` first: the CLI, a study's workers,
Ray's tasks), asks every library for its portable code path, each unless the environment names
one already (:data:`PINS`):

- ``MKL_CBWR=COMPATIBLE``: MKL's conditional numerical reproducibility branch for "Intel or
  Intel compatible CPUs supporting SSE2", documented to give the same results on every such CPU
  (Intel oneMKL Developer Guide, "Getting Started with Conditional Numerical Reproducibility");
  torch's matrix products and the DQN step's wide products are MKL's.
- ``OPENBLAS_CORETYPE=Prescott``: scipy's and numpy's OpenBLAS run their SSE3 kernels whatever
  the CPU (the DQN step's narrow products are OpenBLAS's).
- ``ONEDNN_MAX_CPU_ISA=SSE41``: oneDNN (torch's convolutions) JIT-compiles its SSE4.1 kernels.
- ``ATEN_CPU_CAPABILITY=default``: torch's own kernels run their portable (non-vectorised)
  variants instead of AVX2 or AVX-512 ones.

``NEORL_TORCH_CODE_PATHS=native`` in the environment pins nothing (the libraries' fastest code
for the CPU, bits that depend on it). The compiled (numba) kernels need no pin: none of them
reassociates or contracts float operations, so SIMD width changes their speed, not their bits.

:func:`code_path` says what is in effect in this process; a study records it in every run file.
Importing this module loads nothing but ``os`` and ``sys``.
"""

from __future__ import annotations

import os
import sys
from typing import Any

#: Each library's portable code path, set unless the environment names another.
PINS = {
    "MKL_CBWR": "COMPATIBLE",
    "OPENBLAS_CORETYPE": "Prescott",
    "ONEDNN_MAX_CPU_ISA": "SSE41",
    "ATEN_CPU_CAPABILITY": "default",
}
#: The variable that turns pinning off: "pinned" (default) or "native".
CHOICE_VARIABLE = "NEORL_TORCH_CODE_PATHS"
#: Modules that load a library reading a pinned variable; loaded before the pin, it may not hold.
_LIBRARY_MODULES = ("torch", "scipy.linalg", "numpy")
#: MKL's numbers for its CNR branches (``mkl_cbwr_get(MKL_CBWR_BRANCH)``), from mkl_cbwr.h.
_MKL_BRANCHES = {1: "OFF", 2: "AUTO", 3: "COMPATIBLE", 4: "SSE2", 6: "SSE4_2", 8: "AVX",
                 9: "AVX2", 10: "AVX512_MIC", 11: "AVX512", 12: "AVX512_MIC_E1",
                 13: "AVX512_E1"}

#: What :func:`pin_code_paths` found: the library modules loaded before it ran.
_LOADED_BEFORE: list[str] = []


def choice() -> str:
    """``NEORL_TORCH_CODE_PATHS``: "pinned" (default) or "native"; ValueError otherwise."""
    value = os.environ.get(CHOICE_VARIABLE, "pinned")
    if value not in ("pinned", "native"):
        raise ValueError(f"{CHOICE_VARIABLE} must be 'pinned' or 'native', got {value!r}")
    return value


def pin_code_paths() -> None:
    """Set :data:`PINS` in the environment (each unless set), before the libraries load."""
    if choice() == "native":
        return
    _LOADED_BEFORE[:] = [m for m in _LIBRARY_MODULES if m in sys.modules]
    for name, value in PINS.items():
        os.environ.setdefault(name, value)


def _mkl_branch() -> str | None:
    """MKL's CNR branch in effect (torch's MKL), or None where torch has none."""
    import ctypes

    import torch

    if not torch.backends.mkl.is_available():
        return None
    path = os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so")
    try:
        get = ctypes.CDLL(path).mkl_serv_cbwr_get
    except (OSError, AttributeError):
        return None
    get.restype, get.argtypes = ctypes.c_int, [ctypes.c_int]
    branch = get(1)  # MKL_CBWR_BRANCH
    return _MKL_BRANCHES.get(branch, str(branch))


def code_path() -> dict[str, Any]:
    """The code paths in effect in this process, as a run file records them.

    ``choice`` ("pinned" or "native"), each pinned variable's value in the environment (None if
    unset), what the libraries report (MKL's CNR branch, OpenBLAS's kernels, torch's CPU
    capability; loads torch and scipy's BLAS) and ``loaded_before_pin``: library modules that
    were loaded before the pin (those may not follow it; the reports above say what did).
    """
    import scipy.linalg.cython_blas  # noqa: F401  (the OpenBLAS the DQN step calls)
    import threadpoolctl
    import torch

    blas = sorted({info.get("architecture") or "?" for info in threadpoolctl.threadpool_info()
                   if info.get("internal_api") == "openblas"})
    return {
        "choice": choice(),
        **{name: os.environ.get(name) for name in PINS},
        "mkl_branch": _mkl_branch(),
        "openblas_core": blas,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "loaded_before_pin": list(_LOADED_BEFORE),
    }
