"""Test settings shared by every tier.

The tests mirror the packages: ``tests/agent`` (rfloc_agent), ``tests/emulator``
(radio_emulator), and ``tests/system`` (processes over Zenoh), whose tests carry the ``system``
marker: ``pytest -m "not system"`` runs the fast tier alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "rfloc", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("rfloc")

SYSTEM = Path(__file__).parent / "system"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test under ``tests/system`` is a ``system`` test."""
    for item in items:
        if SYSTEM in Path(item.path).parents:
            item.add_marker(pytest.mark.system)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
