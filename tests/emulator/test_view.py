"""What the live view shows (``radio_emulator/tools/view.py``): an estimate placed over the truth by
the scoring's alignment lands on the truth, mirrored or not; the running figures count."""

from __future__ import annotations

import numpy as np
import pytest

from radio_emulator.tools.view import RunningFigures, to_world, view_of
from rfloc_agent.estimator.alignment import MIRROR_Y, rotation_matrix
from rfloc_agent.wire.messages import Estimate, Truth

PLACED = 1e-9
"""Tolerance of a noise-free estimate placed back over the truth [m]."""
TRUTH = Truth(4, 0.2, (1, 2, 3, 4), np.array([[1.0, 2.0], [4.0, 2.5], [3.0, -1.0], [-2.0, 0.5]]))


def estimate_of(src: int, angle: float, mirrored: bool, cov_m2: float = 0.04) -> Estimate:
    """A noise-free estimate of robot ``src``: the truth about ``src``, mirrored (or not) and
    rotated -- what the estimator's arbitrary frame may be."""
    i = TRUTH.ids.index(src)
    local = TRUTH.pos_m - TRUTH.pos_m[i]
    if mirrored:
        local = local * MIRROR_Y
    pos = local @ rotation_matrix(angle)
    cov = np.tile(np.eye(2) * cov_m2, (4, 1, 1))
    return Estimate(src, TRUTH.slot, TRUTH.t, TRUTH.ids, pos, cov, profile="improved")


@pytest.mark.parametrize("mirrored", [False, True])
@pytest.mark.parametrize("angle", [0.0, 0.7, -2.5])
def test_an_estimate_is_placed_over_the_truth(angle, mirrored):
    view = view_of(estimate_of(3, angle, mirrored), TRUTH)
    assert view.mirrored is mirrored
    np.testing.assert_allclose(to_world(view), TRUTH.pos_m, atol=PLACED)
    np.testing.assert_allclose(view.translation_m, TRUTH.pos_m[2])
    assert max(view.error_m.values()) < PLACED and set(view.error_m) == {1, 2, 4}
    assert view.nees == pytest.approx(0.0, abs=1e-12)
    # the covariance goes through the same reflection: still the same isotropic one here
    np.testing.assert_allclose(view.cov_m2, np.tile(np.eye(2) * 0.04, (4, 1, 1)), atol=1e-15)


def test_a_robot_alone_is_not_placed():
    alone = Estimate.alone(2, 4, 0.2, "improved")
    assert view_of(alone, TRUTH) is None


def test_running_figures_count_coverage_nees_missing_and_late():
    figures = RunningFigures(warmup_s=0.0)
    shifted = estimate_of(1, 0.0, False, cov_m2=1.0)
    pos = shifted.pos_m.copy()
    pos[1] += [1.5, 0.0]  # robot 2 off: the alignment spreads it over the team
    est = Estimate(1, 4, 0.2, TRUTH.ids, pos, shifted.cov_m2, profile="improved")
    view = view_of(est, TRUTH)
    figures.slot_started(4, TRUTH.ids)
    figures.add(view)  # slot 4 is not final yet
    figures.slot_started(6, TRUTH.ids)  # slot 4 final: robots 2, 3, 4 missing
    assert figures.missing == 3 and figures.late == 0
    figures.add(view)  # slot 4 again, after it was final: late
    assert figures.late == 1
    m2 = view.mahalanobis2
    assert figures.samples == 2 * m2.size
    assert figures.coverage(3) == pytest.approx(float((m2 <= 9).mean()))
    assert figures.nees_mean == pytest.approx(float(m2.mean()))
    message = figures.as_message(6, 0.3)
    assert message["missing"] == 3 and set(message["error_m"]) == {"1"}
