"""The compiled DQN step's matrix product (MKL's or scipy's sgemm) against numpy's."""

import os
import subprocess
import sys

import numpy as np
import pytest
from numba import njit

from neorl_torch.baselines import _sgemm


@njit
def _product(a, b, out, trans_a, trans_b):
    _sgemm.sgemm(a, b, out, trans_a, trans_b)


@pytest.mark.parametrize("columns", [3, _sgemm.NARROW_BELOW, 40])  # narrow (scipy), wide
@pytest.mark.parametrize("trans_a", [False, True])
@pytest.mark.parametrize("trans_b", [False, True])
def test_product_matches_numpy(columns, trans_a, trans_b):
    rng = np.random.default_rng(columns)
    M, K = 9, 70
    a = rng.standard_normal((K, M) if trans_a else (M, K), dtype=np.float32)
    b = rng.standard_normal((columns, K) if trans_b else (K, columns), dtype=np.float32)
    out = np.full((M, columns), np.nan, np.float32)  # every element must be written
    _product(a, b, out, trans_a, trans_b)
    expected = (a.T if trans_a else a).astype(np.float64) @ (b.T if trans_b else b)
    np.testing.assert_allclose(out, expected, rtol=1e-5, atol=1e-4)


def _library_in_subprocess(value):
    env = {**os.environ, _sgemm.LIBRARY_VARIABLE: value}
    code = "from neorl_torch.baselines import _sgemm; print(_sgemm.LIBRARY)"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)


def test_library_variable_forces_scipy_and_rejects_unknown_names():
    assert _library_in_subprocess("scipy").stdout.strip() == "scipy"
    bad = _library_in_subprocess("cublas")
    assert bad.returncode != 0
    assert "NEORL_TORCH_SGEMM must be 'mkl' or 'scipy', got 'cublas'" in bad.stderr
