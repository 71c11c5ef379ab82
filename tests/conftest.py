"""Shared test fixtures: the real-data folder, small configs, and one JAX set-up for all tests."""

from __future__ import annotations

import os
from pathlib import Path

import jax
import pytest

jax.config.update("jax_platform_name", "cpu")

REPO = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    """``$JAXPLORE_SHARED_DATA`` or ``../shared/data`` beside the repository."""
    env = os.environ.get("JAXPLORE_SHARED_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The real laser logs and maps. Skipped when absent, but a failure under ``CI=true``."""
    path = shared_data_dir()
    if not path.is_dir():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but the shared data folder {path} is missing")
        pytest.skip(f"shared data folder {path} not found (set JAXPLORE_SHARED_DATA)")
    return path
