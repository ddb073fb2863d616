"""Shared fixtures: the real inputs under ../shared/data (skipped where a clone has none), one
torch thread; a cache folder of the test run's own for the plan's measured speeds."""

import os
import shutil
import tempfile
from pathlib import Path

import pytest
import torch

from torchdeblur.cost import CACHE_ENV

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def pytest_configure(config):
    """The run (and the commands it starts) measures this machine's speeds afresh, in a folder
    of its own, instead of reading or writing the user's cache."""
    config._speeds_cache = tempfile.mkdtemp(prefix="torchdeblur-test-cache-")
    os.environ[CACHE_ENV] = config._speeds_cache


def pytest_unconfigure(config):
    shutil.rmtree(getattr(config, "_speeds_cache", ""), ignore_errors=True)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` beside the repository; tests using it skip where it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real IMU logs not available: {SHARED_DATA} is absent (a user's clone has no ../shared)")
    return SHARED_DATA


@pytest.fixture(scope="module")
def one_thread():
    """One intra-op torch thread for a module of tiny tensors: ``pytestmark =
    pytest.mark.usefixtures("one_thread")``. On a shared 2-core machine two threads make small
    FFTs hundreds of times slower whenever the other core is busy (measured: 15 ms instead of
    0.05 ms for a 30 x 32 ``rfft2``)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
