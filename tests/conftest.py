"""Test settings shared by every tier.

The tests mirror the packages: ``tests/agent`` (rfloc_agent), ``tests/emulator``
(radio_emulator), and ``tests/system`` (processes over Zenoh), whose tests carry the ``system``
marker: ``pytest -m "not system"`` runs the fast tier alone.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "rfloc", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("rfloc")

SYSTEM = Path(__file__).parent / "system"
BUILD_TIMEOUT_S = 900.0


def pytest_configure(config: pytest.Config) -> None:
    """Build the native kernels for this checkout once, before any test imports rfloc, as the
    launcher does (``radio_emulator.tools.harness.prepare_kernels``): the tests, and every
    process they start, then run the backend users run. In a separate process, so that this
    one decides its backend only when a test first imports the kernels. ``RFLOC_NATIVE=0``
    runs the suite on numba alone."""
    if os.environ.get("RFLOC_NATIVE", "") in ("0", "false", "no") or os.environ.get(
        "RFLOC_NO_JIT", ""
    ) in ("1", "true", "yes"):
        return
    capture = config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled() if capture else contextlib.nullcontext():
        done = subprocess.run(
            [sys.executable, "-m", "radio_emulator.tools.kernels_cli", "build", "--quiet"],
            timeout=BUILD_TIMEOUT_S,
            check=False,
        )
    if done.returncode != 0:
        print("conftest: the native kernels could not be built; the tests run on numba")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test under ``tests/system`` is a ``system`` test."""
    for item in items:
        if SYSTEM in Path(item.path).parents:
            item.add_marker(pytest.mark.system)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
