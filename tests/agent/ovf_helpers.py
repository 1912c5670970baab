"""Shared by the agent tests: the OVF backends to parametrise over, one numba thread per module."""

import pytest

from neorl_torch.agent.ovf import numba_available

BACKENDS = [
    "torch",
    pytest.param(
        "numba", marks=pytest.mark.skipif(not numba_available(), reason="numba is not installed")
    ),
]


@pytest.fixture(autouse=True, scope="module")
def one_numba_thread():
    """Run the numba kernels on one thread while this module's tests run.

    The tests hold at most a few runs, so threads over runs buy nothing, while on a busy machine
    (a CI runner, pytest-xdist) the OpenMP pool waits on descheduled threads at every call and a
    2 ms test takes seconds. The kernels' results do not depend on the thread count (each run
    owns its weights), which test_ovf.py checks.
    """
    if not numba_available():
        yield
        return
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)
