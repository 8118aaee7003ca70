"""Test configuration.

float64 is enabled for the whole suite so that reference comparisons can be
made at 1e-9; float32 tests pass float32 arrays explicitly (the engine follows
the input dtype).
"""

from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="session")
def shared_dir():
    """The project's shared data folder (../shared), or skip when absent."""
    if not SHARED.is_dir():
        pytest.skip("../shared is absent (fresh clone)")
    return SHARED


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop compiled programs after each test module.

    Modules compile their own solver variants; keeping every one alive made
    a worker grow past 5 GB on the 2-core CI box.
    """
    yield
    jax.clear_caches()
