"""Held-out variants of a recorded session (``radio_emulator/world/variants.py``): the split
rule, robot subsets and 1-s window means, with known answers and properties."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from radio_emulator.world.ranges import MeasuredRanges, PairRanges
from radio_emulator.world.scenarios import tiers4
from radio_emulator.world.variants import HALVES, Variant, half, subset, variants, window_means


def ranges_of(pairs: dict) -> MeasuredRanges:
    return MeasuredRanges(
        {
            k: PairRanges(np.asarray(t, float), np.asarray(r, float), None)
            for k, (t, r) in pairs.items()
        },
        False,
        Counter(),
        "made up",
    )


def test_the_split_is_by_the_parity_of_the_ids_sum_and_fixed():
    assert half((1, 2, 3)) == "tuning" and half((3, 4, 5)) == "tuning"
    assert half((3, 5, 7)) == "held-out" and half((1, 2, 4)) == "held-out"
    every = variants()
    # tests 3 and 1, C(7,3) + C(7,4) + C(7,5) = 91 subsets, two rates
    assert len(every) == 2 * 91 * 2 and len(set(every)) == len(every)
    count = Counter((v.half, len(v.robots)) for v in every)
    # each half has every team size, about as many variants
    assert all(count[(h, size)] >= 36 for h in HALVES for size in (3, 4, 5))
    assert sum(count[("tuning", s)] for s in (3, 4, 5)) == 188
    # both rates and both sessions of a subset fall in the same half
    by_subset: dict = {}
    for v in every:
        by_subset.setdefault(v.robots, set()).add(v.half)
    assert all(len(h) == 1 for h in by_subset.values())


def test_window_means_known_answer():
    r = ranges_of({(1, 2): ([0.0, 0.3, 0.9, 1.2, 2.5, 2.7], [1.0, 2.0, 3.0, 5.0, 7.0, 9.0])})
    p = window_means(r, 1.0).pairs[(1, 2)]
    # windows [0, 1), [1, 2), [2, 3): stamped at their ends, the last at the last exchange
    np.testing.assert_allclose(p.t_s, [1.0, 2.0, 2.7])
    np.testing.assert_allclose(p.range_m, [2.0, 5.0, 8.0])
    assert p.rssi_dbm is None


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0.0, 30.0, allow_nan=False), min_size=1, max_size=60, unique=True),
    st.floats(0.2, 3.0),
)
def test_window_means_stay_in_the_span_ordered_and_between_their_exchanges(times, window):
    t = np.sort(np.asarray(times))
    rng = np.random.default_rng(len(times))
    values = rng.uniform(1.0, 10.0, t.size)
    p = window_means(ranges_of({(1, 2): (t, values)}), window).pairs[(1, 2)]
    assert np.all(np.diff(p.t_s) > 0)
    assert p.t_s[0] > t[0] - 1e-12 and p.t_s[-1] <= t[-1] + 1e-12
    assert values.min() - 1e-12 <= p.range_m.min() and p.range_m.max() <= values.max() + 1e-12
    assert p.t_s.size <= t.size


def test_a_subset_keeps_its_robots_truth_and_exchanges_only():
    truth, ranges = tiers4(3)
    sub, r = subset(truth, ranges, (5, 3, 7))
    assert sub.ids == (3, 5, 7)
    np.testing.assert_array_equal(sub.xy_m[:, 1], truth.xy_m[:, truth.ids.index(5)])
    assert set(r.pairs) == {(3, 5), (3, 7), (5, 7)}
    assert r.pairs[(3, 5)] is ranges.pairs[(3, 5)]
    with pytest.raises(ValueError, match="3 or more"):
        subset(truth, ranges, (1, 2))
    with pytest.raises(ValueError, match="3 or more"):
        subset(truth, ranges, (1, 2, 9))


def test_a_1hz_variant_has_about_one_mean_per_pair_and_second():
    truth, ranges = tiers4(3)
    v = Variant(3, (1, 4, 6, 7), "1hz")
    _, r = v.build(truth, ranges)
    assert len(r.pairs) == 6 and v.label == "test3 r1,4,6,7 1hz"
    for pair in r.pairs.values():
        assert abs(pair.t_s.size - truth.duration_s) <= 2
        assert np.all(np.diff(pair.t_s) > 0.5)


TRIANGLE_COVERAGE3_MIN = 0.9
"""Least share of true positions inside 3 sigma for a triangle of real UWB ranges (ideal 98.9 %;
before the offsets' prior was carried into the ellipses, 0-10 %)."""
TRIANGLE_COVERAGE1_MAX = 0.9
"""Most of them inside 1 sigma (ideal 39.3 %): ellipses wider than that say nothing."""


def test_a_triangle_of_real_ranges_keeps_what_it_cannot_tell_in_its_ellipses():
    """Three robots cannot tell their range offsets from their distances (docs/design.md
    §4.10): the default profile on measured ranges keeps the offsets' prior in the ellipses
    instead of shrinking them as if the offsets were known."""
    from radio_emulator.evaluation.simulation import run
    from radio_emulator.world.spec import RunSpec
    from rfloc_agent.estimator.profiles import (
        MEASURED_RANGES_PROFILE,
        AgentConfig,
        profile_ranging,
    )

    truth, ranges = Variant(3, (1, 2, 3), "raw").build(*tiers4(3))
    spec = RunSpec(truth, 0, 30.0, "triangle", ranges=ranges)
    name = MEASURED_RANGES_PROFILE
    samples = run(
        spec, AgentConfig(profile=name, ranging=profile_ranging(name, tof_bias_m=0))
    ).samples
    s = samples.select(samples.t_s >= 10.0)
    assert len(s) > 1000
    assert np.mean(s.mahalanobis2 <= 9.0) >= TRIANGLE_COVERAGE3_MIN
    # honest, not merely wide: the ellipses are not so large that everything falls inside 1 sigma
    assert 0.5 < np.mean(s.mahalanobis2) < 4.0
    assert np.mean(s.mahalanobis2 <= 1.0) < TRIANGLE_COVERAGE1_MAX
