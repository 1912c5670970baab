"""Single-precision matrix products for the compiled DQN step, on the fastest BLAS at hand.

numba's ``np.dot`` calls scipy's OpenBLAS. torch's x86 wheels carry Intel MKL and export its
Fortran ``sgemm_``, which on the DQN step's products runs 1.3-2.3x faster on one core: 19 us
against 31-39 us for a batch of 128 through a 128 x 128 layer, 12-14 against 30 us for that
layer's weight gradient over 64 samples (``benchmarks/sgemm_libraries.py``). OpenBLAS stays
faster for products with few output columns (the 4 action values: 1.5 against 5-7 us), so
those go to scipy's, unless the code paths are pinned (the default, :mod:`neorl_torch.code_paths`:
MKL's portable COMPATIBLE branch then beats OpenBLAS's portable kernels there too, and makes
every product). Where torch has no MKL (other platforms), every product goes to scipy's.
``NEORL_TORCH_SGEMM=scipy`` in the environment forces scipy's everywhere. The libraries' own
code paths (``NEORL_TORCH_CODE_PATHS=native``) give bits that depend on the CPU and on the
library: on an AMD EPYC, MKL's and scipy's differ, and so do MKL's native and COMPATIBLE
branches; the pinned ones are the same on every x86-64 CPU as far as MKL documents its branch.

Both libraries are registered with llvmlite under fixed symbol names, so the kernels that call
them are cached on disk like any others and bind to the libraries of the process that loads
them. numba keys a cached kernel to its own file, not to this one: a change here fails
``tests/test_kernel_cache.py`` until ``dqn_step.KERNEL_DEPENDENCIES_SHA256`` is updated, which
makes numba compile the step afresh (kernels cached before would keep calling the old code, or,
were a symbol renamed, nothing). MKL's threads are torch's (``torch.set_num_threads``);
OpenBLAS's are held by ``threadpoolctl`` where the DQN loop runs.
"""

from __future__ import annotations

import ctypes
import os

import llvmlite.binding as llvm
import numpy as np
import torch
from numba import njit, types

from neorl_torch import code_paths

#: Symbol names the kernels call: the wide products' library (MKL where torch has it, else
#: scipy's) and the narrow products' (scipy's).
WIDE, NARROW = "neorl_torch_sgemm_wide", "neorl_torch_sgemm_narrow"
#: Output columns below which a product goes to scipy's OpenBLAS.
NARROW_BELOW = 16
#: The environment variable that picks the wide products' library: "mkl" (default) or "scipy".
LIBRARY_VARIABLE = "NEORL_TORCH_SGEMM"


def _mkl_sgemm() -> int | None:
    """The address of MKL's ``sgemm_`` in torch's CPU library, or None if it has none."""
    if not torch.backends.mkl.is_available():
        return None
    path = os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so")
    try:
        return ctypes.cast(ctypes.CDLL(path).sgemm_, ctypes.c_void_p).value
    except (OSError, AttributeError):
        return None


def _scipy_sgemm() -> int:
    """The address of scipy's ``sgemm`` (from ``scipy.linalg.cython_blas``'s C API capsule)."""
    from scipy.linalg import cython_blas

    capsule = cython_blas.__pyx_capi__["sgemm"]
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype = ctypes.c_char_p
    api.PyCapsule_GetName.argtypes = [ctypes.py_object]
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    return api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))


def _wide_library() -> tuple[str, int]:
    """(name, address) of the wide products' sgemm, as ``NEORL_TORCH_SGEMM`` asks."""
    wanted = os.environ.get(LIBRARY_VARIABLE, "mkl")
    if wanted not in ("mkl", "scipy"):
        raise ValueError(f"{LIBRARY_VARIABLE} must be 'mkl' or 'scipy', got {wanted!r}")
    mkl = _mkl_sgemm() if wanted == "mkl" else None
    return ("mkl", mkl) if mkl is not None else ("scipy", _scipy_sgemm())


def _narrow_library(wide: str, wide_address: int) -> tuple[str, int]:
    """(name, address) of the narrow products' sgemm: scipy's, or the wide one's if pinned.

    With the code paths pinned (:mod:`neorl_torch.code_paths`), MKL's COMPATIBLE branch beats
    OpenBLAS's portable (Prescott) kernels on the 4-column products too (6 against 29 us,
    ``NEORL_TORCH_CODE_PATHS=pinned python benchmarks/sgemm_libraries.py``), and one library
    then makes every product.
    """
    if wide == "mkl" and code_paths.choice() == "pinned":
        return wide, wide_address
    return "scipy", _scipy_sgemm()


#: The library of the wide products in this process: "mkl" or "scipy".
LIBRARY, _wide_address = _wide_library()
#: The library of the narrow products (fewer than NARROW_BELOW output columns).
NARROW_LIBRARY, _narrow_address = _narrow_library(LIBRARY, _wide_address)
llvm.add_symbol(WIDE, _wide_address)
llvm.add_symbol(NARROW, _narrow_address)

# Fortran sgemm(transa, transb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc), every argument
# a pointer; declared as pointer-sized integers, which the 64-bit C ABIs pass alike.
_SIGNATURE = types.void(*([types.intp] * 13))
_wide = types.ExternalFunction(WIDE, _SIGNATURE)
_narrow = types.ExternalFunction(NARROW, _SIGNATURE)
_NO, _TRANSPOSE = ord("N"), ord("T")


@njit(inline="always")
def sgemm(a, b, out, trans_a, trans_b):  # pragma: no cover - compiled
    """``out = op(a) @ op(b)`` in float32, ``op`` the transpose where asked.

    Args:
        a (float32 [M, K], or [K, M] with ``trans_a``; C-contiguous): left factor.
        b (float32 [K, N], or [N, K] with ``trans_b``; C-contiguous): right factor.
        out (float32 [M, N], C-contiguous): written.
        trans_a (bool): use ``a.T``.
        trans_b (bool): use ``b.T``.
    """
    M, N = out.shape
    K = a.shape[0] if trans_a else a.shape[1]
    # a row-major out is a column-major out.T = op(b).T @ op(a).T: BLAS gets b, then a
    dims = np.empty(6, np.int32)  # m, n, k, ldb, lda, ldc in BLAS's column-major terms
    dims[0], dims[1], dims[2] = N, M, K
    dims[3], dims[4], dims[5] = b.shape[1], a.shape[1], N
    flags = np.empty(2, np.uint8)
    flags[0] = _TRANSPOSE if trans_b else _NO
    flags[1] = _TRANSPOSE if trans_a else _NO
    scalars = np.empty(2, np.float32)  # alpha, beta
    scalars[0], scalars[1] = 1.0, 0.0
    d, f, s = dims.ctypes.data, flags.ctypes.data, scalars.ctypes.data
    if N < NARROW_BELOW:
        _narrow(f, f + 1, d, d + 4, d + 8, s, b.ctypes.data, d + 12, a.ctypes.data, d + 16,
                s + 4, out.ctypes.data, d + 20)
    else:
        _wide(f, f + 1, d, d + 4, d + 8, s, b.ctypes.data, d + 12, a.ctypes.data, d + 16,
              s + 4, out.ctypes.data, d + 20)
    # numba frees an array after its last use, which the raw pointers above do not count as:
    # these uses keep the arguments' memory alive until BLAS has read it
    dims[0] = flags[0] = 0
    scalars[0] = 0.0
