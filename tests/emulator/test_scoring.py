import math

import numpy as np
import pytest

from radio_emulator.evaluation.scoring import (
    Scorer,
    coverage,
    crb_stats,
    ideal_coverage,
    mahalanobis2,
    summarise,
)
from rfloc_agent.estimator.alignment import rotation_matrix
from rfloc_agent.estimator.covariance import fisher_covariance
from rfloc_agent.wire.messages import Estimate
from rfloc_agent.wire.tdma import SLOT_S

IDS = (1, 2, 3, 4)


def estimate(pos, cov, slot=0, src=1):
    return Estimate(
        src=src, slot=slot, t=slot * SLOT_S, ids=IDS, pos_m=pos, cov_m2=cov, profile="paper"
    )


def test_mahalanobis_known_answer():
    cov = np.array([[4.0, 0.0], [0.0, 1.0]])
    assert mahalanobis2(np.array([2.0, 1.0]), cov) == pytest.approx(2.0)
    C = np.array([[2.0, 0.5], [0.5, 1.0]])
    e = np.array([0.3, -0.7])
    assert mahalanobis2(e, C) == pytest.approx(e @ np.linalg.inv(C) @ e, rel=1e-9)


def test_perfect_estimate_in_any_frame_scores_zero_error():
    truth = np.array([[10.0, 10.0], [13.0, 10.0], [10.0, 14.0], [15.0, 16.0]])
    est = (truth - truth[0]) @ rotation_matrix(1.1) * [-1.0, 1.0]  # rotated and mirrored
    s = Scorer()
    s.add(estimate(est, np.tile(np.eye(2), (4, 1, 1))), truth, IDS)
    out = s.samples()
    assert len(out) == 3
    np.testing.assert_allclose(out.error_m, 0.0, atol=1e-9)
    np.testing.assert_allclose(out.paper_error_m, 0.0, atol=1e-9)
    np.testing.assert_array_equal(out.target, [2, 3, 4])


def test_calibrated_gaussian_estimates_reach_ideal_coverage():
    rng = np.random.default_rng(5)
    truth = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 6.0], [7.0, 8.0]])
    C = np.array([[0.04, 0.01], [0.01, 0.02]])
    s = Scorer()
    for k in range(3000):
        pos = truth + np.r_[[[0, 0]], rng.multivariate_normal([0, 0], C, size=3)]
        s.add(estimate(pos, np.tile(C, (4, 1, 1)), slot=k), truth, IDS)
    out = summarise(s.samples(), warmup_s=0.0)
    for k in ("1", "2", "3"):
        # the least-squares frame absorbs a little of the noise (it fits a rotation), so the
        # coverage is at or slightly above the ideal
        assert out["coverage"][k] == pytest.approx(ideal_coverage()[k], abs=0.06)
    assert 1.0 < out["nees_mean"] < 2.2


def test_warmup_is_excluded():
    truth = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 6.0], [7.0, 8.0]])
    s = Scorer()
    for k in range(400):
        err = 3.0 if k < 200 else 0.0
        pos = truth + np.r_[[[0, 0]], [[err, 0]] * 3]
        s.add(estimate(pos, np.tile(np.eye(2), (4, 1, 1)), slot=k), truth, IDS)
    out = summarise(s.samples(), warmup_s=10.0)
    assert out["samples"] == 3 * 200
    assert out["mean_error_m"] == pytest.approx(0.0, abs=1e-9)


def test_coverage_counts():
    d2 = np.array([0.5, 1.0, 3.9, 8.9, 99.0, math.inf])
    c = coverage(d2)
    assert c["1"] == pytest.approx(2 / 6)
    assert c["2"] == pytest.approx(3 / 6)
    assert c["3"] == pytest.approx(4 / 6)
    assert c["10"] == pytest.approx(5 / 6)


def test_the_bound_is_scored_for_estimates_with_link_variances():
    truth = np.array([[10.0, 10.0], [13.0, 10.0], [10.0, 14.0], [15.0, 16.0]])
    W = np.full((4, 4), 0.3)
    np.fill_diagonal(W, 0.0)
    pos = truth - truth[0]
    cov = np.tile(np.eye(2), (4, 1, 1))
    s = Scorer()
    with_w = Estimate(1, 0, 0.0, IDS, pos, cov, "improved", link_var_m2=W)
    s.add(with_w, truth, IDS)
    s.add(estimate(pos, cov, slot=1), truth, IDS)  # no link variances: no bound
    unknown = W.copy()
    unknown[1, 2] = unknown[2, 1] = math.inf
    s.add(Estimate(1, 2, 0.1, IDS, pos, cov, "improved", link_var_m2=unknown), truth, IDS)
    out = s.samples()
    bound = fisher_covariance(truth, W, 0)
    expected = bound.diagonal().reshape(-1, 2).sum(axis=1)
    np.testing.assert_allclose(out.crb_m2[out.slot == 0], expected, rtol=1e-12)
    assert np.all(np.isnan(out.crb_m2[out.slot != 0]))


def test_crb_stats_known_answer():
    error = np.array([1.0, 1.0, 3.0])
    crb = np.array([0.25, 0.25, math.nan])
    out = crb_stats(error, crb)
    assert out["crb_samples"] == 2
    assert out["crb_rms_m"] == pytest.approx(0.5)
    assert out["rms_over_crb"] == pytest.approx(2.0)
    assert math.isnan(crb_stats(error, np.full(3, math.nan))["rms_over_crb"])


def test_scores_are_the_same_in_chunks_spooled_to_a_file_or_in_one_batch():
    """The scorer scores each group ``chunk`` estimates at a time and may keep only the scores,
    on disk: the samples are identical to one batch's, in the same order, and only the
    unscored rest of each group is held."""
    import tempfile

    rng = np.random.default_rng(8)
    truth = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 6.0], [7.0, 8.0]])
    W = np.full((4, 4), 0.2)
    np.fill_diagonal(W, 0.0)
    C = np.tile(np.diag([0.04, 0.02]), (4, 1, 1))
    added = []
    for k in range(700):
        for src, ids in ((1, IDS), (2, IDS), (3, IDS[:3])):
            pos = truth[[i - 1 for i in ids]] + rng.normal(scale=0.2, size=(len(ids), 2))
            link_var = W[: len(ids), : len(ids)] if k % 3 else None
            est = Estimate(
                src, k, k * SLOT_S, ids, pos, C[: len(ids)], "improved", link_var_m2=link_var
            )
            added.append(est)
    one = Scorer(chunk=10**9)
    with tempfile.TemporaryFile() as f:
        chunked, spooled = Scorer(chunk=64), Scorer(chunk=50, spool=f)
        for scorer in (one, chunked, spooled):
            for est in added:
                scorer.add(est, truth, IDS)
        assert max((len(p) for p in spooled._pending.values()), default=0) < 50  # the rest
        assert f.tell() > 0  # the scores went to the file
        want = one.samples()
        for got in (chunked.samples(), spooled.samples()):
            for name in Scorer.FIELDS:
                np.testing.assert_array_equal(getattr(got, name), getattr(want, name), name)
        assert spooled.count == len(added) and len(want) == 700 * (3 + 3 + 2)
    with pytest.raises(ValueError, match="chunk"):
        Scorer(chunk=0)


def test_the_links_actual_error_variances_known_answer():
    """Each direction's mean squared error against the true distance; both directions of a
    link combined as independent measurements; a link never measured is unknown."""
    from radio_emulator.evaluation.scoring import LinkErrors

    truth = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 10.0]])  # |1-2| = 5, |1-3| = 10
    links = LinkErrors(IDS[:3])
    for err in (0.5, -0.5):  # robot 1 measures 1-2 with mean squared error 0.25
        links.add(1, IDS[:3], [0.0, 5.0 + err, 10.0 + 2 * err], [0.0, 0.1, 0.1], truth)
    links.add(2, IDS[:3], [5.0 + 1.0, 0.0, 0.0], [0.1, 0.0, math.inf], truth)  # 2-3 unknown
    W = links.variances()
    assert W[0, 1] == W[1, 0] == pytest.approx(1.0 / (1 / 0.25 + 1 / 1.0))
    assert W[0, 2] == W[2, 0] == pytest.approx(1.0)  # one direction only: its own
    assert W[1, 2] == math.inf and np.all(np.diag(W) == 0.0)


def test_the_actual_bound_is_the_bound_of_the_true_geometry_for_whole_team_estimates():
    from radio_emulator.evaluation.scoring import actual_bounds

    truth = np.array([[[10.0, 10.0], [13.0, 10.0], [10.0, 14.0], [15.0, 16.0]]] * 3)
    W = np.full((4, 4), 0.3)
    np.fill_diagonal(W, 0.0)
    s = Scorer()
    cov = np.tile(np.eye(2), (4, 1, 1))
    s.add(estimate(truth[0] - truth[0, 0], cov, slot=1, src=1), truth[0], IDS)
    part = Estimate(2, 2, 0.1, IDS[:3], truth[0, :3] - truth[0, 1], cov[:3], "improved")
    s.add(part, truth[0], IDS)  # not the whole team: no bound
    samples = s.samples()
    got = actual_bounds(samples, truth, IDS, W)
    expected = fisher_covariance(truth[1], W, 0).diagonal().reshape(-1, 2).sum(axis=1)
    np.testing.assert_allclose(got[samples.agent == 1], expected, rtol=1e-12)
    assert np.all(np.isnan(got[samples.agent == 2]))
    W[1, 2] = W[2, 1] = math.inf  # a link never measured: no bound at all
    assert np.all(np.isnan(actual_bounds(samples, truth, IDS, W)))


def test_the_chunks_of_groups_that_start_together_fall_due_in_different_calls():
    """20 agents of a team each send one estimate per slot from the same slot on: no two of
    their groups are scored in the same slot, and every estimate is still scored once."""
    ids = tuple(range(1, 21))
    truth = np.column_stack([np.arange(20.0), np.arange(20.0) % 7])
    cov = np.tile(np.eye(2), (20, 1, 1))
    chunk = 256
    scorer = Scorer(chunk=chunk)
    scored_in_slot = []
    for slot in range(3 * chunk):
        before = len(scorer._scored)
        for src in ids:
            est = Estimate(src, slot, slot * SLOT_S, ids, truth + 0.1, cov, "improved")
            scorer.add(est, truth, ids)
        scored_in_slot.append(len(scorer._scored) - before)
    assert max(scored_in_slot) == 1
    assert sum(scored_in_slot[:chunk]) == 20  # every group's first chunk within one chunk
    assert len(scorer.samples()) == 3 * chunk * 20 * 19


FIRST_CHUNK = """
import sys, time
import numpy as np
from radio_emulator.world.channel import warm_up_draws
from radio_emulator.evaluation.scoring import Scorer, warm_up_scoring
from rfloc_agent.wire.messages import Estimate
warm_up_draws()
warm_up_scoring()
before = set(sys.modules)
ids = (1, 2, 3, 4, 5)
truth = np.array([[0.0, 0.0], [6.0, 1.0], [2.0, 7.0], [9.0, 9.0], [12.0, 3.0]])
scorer = Scorer(chunk=4)
for slot in range(4):
    pos = truth - truth[1] + 0.2 * slot
    pos[1] = 0.0
    cov = np.broadcast_to(np.eye(2), (5, 2, 2)).copy()
    scorer.add(Estimate(src=2, slot=slot, t=0.05 * slot, ids=ids, pos_m=pos, cov_m2=cov,
                        profile="improved", measured=(1, 3, 4, 5),
                        link_var_m2=np.full((5, 5), 0.5)), truth, ids)
assert scorer.count == 4 and len(scorer._scored) == 1  # the chunk was scored
assert np.isfinite(scorer.samples().crb_m2).all()  # with its bound
print(sorted(set(sys.modules) - before))
"""


def test_after_the_warm_up_scoring_a_chunk_loads_nothing():
    """A realtime emulator scores its first chunk mid-run: everything that needs loading
    (kernels, scipy's LAPACK) must have been loaded by the warm-up before the run."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", FIRST_CHUNK], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
