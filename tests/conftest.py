"""Shared test setup: every test starts from the same global random state.

Tests draw their own data from seeded generators where the values matter. This fixture makes
the rest (torchrl's default random policy, ``torch.rand`` inputs of shape checks) independent of
which tests ran before, so a test passes or fails the same alone, in the suite, or on a fresh
clone. numpy is only used through seeded ``Generator`` objects, so it needs no reset.
"""

import os
import random

import pytest
import torch

try:  # the fuzzing suite (tests/fuzz) uses hypothesis, from the dev extra
    from hypothesis import HealthCheck, settings
except ImportError:  # pragma: no cover
    settings = None

if settings is not None:
    # CI: few examples, the same ones every run (derandomize), no example database on disk, so
    # the suite stays fast and deterministic. HYPOTHESIS_PROFILE=thorough searches much longer.
    common = {"deadline": None, "database": None,
              "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large,
                                        HealthCheck.function_scoped_fixture]}
    settings.register_profile("ci", max_examples=40, derandomize=True, **common)
    settings.register_profile("thorough", max_examples=2000, **common)
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(autouse=True)
def _same_global_random_state():
    random.seed(0)
    torch.manual_seed(0)
    yield
