"""The benchmark scripts that measure one thread size numba's pool before numba is imported.

numba reads ``NUMBA_NUM_THREADS`` once, when it is imported; a script that imports it (through
the envs) before :func:`neorl_torch.threads.single_thread_libraries` measures with a pool of
every core, and a kernel compiled after that pool started raises RuntimeError.
"""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

CHECK = """
import os, runpy, sys
from neorl_torch.threads import THREAD_VARIABLES  # loads nothing but os
for name in THREAD_VARIABLES:
    os.environ.pop(name, None)
runpy.run_path(sys.argv[1], run_name="imported_by_a_test")
import numba
print(numba.config.NUMBA_NUM_THREADS)
"""


@pytest.mark.parametrize("script", ["chunk_costs.py", "arm_speed.py", "dqn_diagnostics.py"])
def test_a_benchmark_sizes_numba_to_one_thread_before_importing_it(script):
    done = subprocess.run([sys.executable, "-c", CHECK, str(REPO / "benchmarks" / script)],
                          capture_output=True, text=True, cwd=REPO, timeout=120, check=True)
    assert done.stdout.split()[-1] == "1", done.stdout + done.stderr
