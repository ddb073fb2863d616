"""Shared fixtures: the real inputs under ../shared/data (skipped where a clone has none)."""

from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` beside the repository; tests using it skip where it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real IMU logs not available: {SHARED_DATA} is absent (a user's clone has no ../shared)")
    return SHARED_DATA
