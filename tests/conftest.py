"""Shared test setup: every test starts from the same global random state.

Tests draw their own data from seeded generators where the values matter. This fixture makes
the rest (torchrl's default random policy, ``torch.rand`` inputs of shape checks) independent of
which tests ran before, so a test passes or fails the same alone, in the suite, or on a fresh
clone. numpy is only used through seeded ``Generator`` objects, so it needs no reset.
"""

import random

import pytest
import torch


@pytest.fixture(autouse=True)
def _same_global_random_state():
    random.seed(0)
    torch.manual_seed(0)
    yield
