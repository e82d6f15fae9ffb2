"""The in-process reference that the multi-process runs must reproduce (docs/design.md §7)."""

from __future__ import annotations

import numpy as np
import pytest

from radio_emulator.evaluation.simulation import Simulation
from radio_emulator.world.scenarios import build_runs
from rfloc_agent.estimator.profiles import DEFAULT_PROFILE, AgentConfig
from rfloc_agent.wire.messages import Estimate

SAME = 1e-9  # m, m^2: "identical to 1e-9"
ROBOTS = (1, 2, 3, 4, 5)


def in_process(
    duration_s: float, seed: int, profile: str = DEFAULT_PROFILE
) -> dict[tuple[int, int], Estimate]:
    """Every estimate of the in-process simulator of the paper scenario's first run."""
    spec = build_runs("paper", 1, duration_s, seed)[0]
    sim = Simulation(spec, AgentConfig(profile=profile))
    return {(e.src, e.slot): e for e in sim.estimates()}


def assert_same_estimates(
    distributed: dict, reference: dict, slots: int, robots: tuple[int, ...] = ROBOTS
) -> None:
    """Every robot published an estimate of every slot, equal to the reference's to
    :data:`SAME` (the robot alone where the reference has none yet)."""
    for rid in robots:
        for k in range(slots):
            got = distributed.get((rid, k))
            assert got is not None, f"robot {rid} published no estimate for slot {k}"
            ref = reference.get((rid, k))
            if ref is None:
                assert got.ids == (rid,), (rid, k)
                continue
            assert got.ids == ref.ids, (rid, k)
            np.testing.assert_allclose(got.pos_m, ref.pos_m, rtol=0, atol=SAME)
            np.testing.assert_allclose(got.cov_m2, ref.cov_m2, rtol=0, atol=SAME)
            assert got.profile == ref.profile
            np.testing.assert_allclose(got.link_var_m2, ref.link_var_m2, rtol=0, atol=SAME)


SAME_SCORE_REL = 1e-9
"""Relative tolerance between two reports of the same estimates (summed in the order each
process received them)."""
WALL_FIELDS = {"wall_s", "speed_x"}


def assert_same_report(live, recorded, path: str = "") -> None:
    """Equal but for wall-clock fields, numbers to :data:`SAME_SCORE_REL`."""
    assert type(live) is type(recorded), path
    if isinstance(live, dict):
        assert set(live) == set(recorded), (path, set(live) ^ set(recorded))
        for k in live:
            if k not in WALL_FIELDS:
                assert_same_report(live[k], recorded[k], f"{path}.{k}")
    elif isinstance(live, list):
        assert len(live) == len(recorded), path
        for i, (a, b) in enumerate(zip(live, recorded, strict=True)):
            assert_same_report(a, b, f"{path}[{i}]")
    elif isinstance(live, float):
        assert recorded == pytest.approx(live, rel=SAME_SCORE_REL, abs=1e-12), path
    else:
        assert live == recorded, path
