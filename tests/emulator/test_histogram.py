"""Quantiles of a stream in fixed memory (``radio_emulator/evaluation/histogram.py``): within half
a bin
of numpy's exact ones, merged histograms equal one of all values, bad arguments refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from radio_emulator.evaluation.histogram import LogHistogram

HALF_BIN = 10 ** (0.5 / 200)
"""A quantile's largest factor off the exact one, at 200 bins per decade."""


def test_quantiles_of_latencies_are_within_half_a_bin():
    rng = np.random.default_rng(4)
    values = rng.lognormal(mean=np.log(2e-3), sigma=1.0, size=50_000)  # ~2 ms, long tail
    hist = LogHistogram()
    for v in values:
        hist.add(v)
    for q in (0.5, 0.9, 0.99):
        exact = np.quantile(values, q, method="inverted_cdf")
        assert exact / HALF_BIN <= hist.quantile(q) <= exact * HALF_BIN, q
    assert hist.max == values.max() and hist.count == len(values) == len(hist)
    assert hist.total == pytest.approx(values.sum(), rel=1e-12)
    s = hist.summary(1e3)
    assert s["max"] == pytest.approx(values.max() * 1e3) and s["count"] == values.size


@given(st.lists(st.floats(1e-7, 1e4, allow_nan=False), min_size=1, max_size=200))
def test_any_quantile_is_within_half_a_bin_or_clamped(values):
    hist = LogHistogram()
    for v in values:
        hist.add(v)
    for q in (0.0, 0.5, 0.99, 1.0):
        exact = float(np.quantile(values, q, method="inverted_cdf"))
        got = hist.quantile(q)
        assert got <= max(values)
        if 1e-6 < exact < 1e3 / HALF_BIN:  # inside the bins' range
            assert exact / HALF_BIN * (1 - 1e-12) <= got <= exact * HALF_BIN * (1 + 1e-12)


def test_merged_histograms_equal_one_of_every_value_and_negatives_count_as_magnitude():
    a, b, both = LogHistogram(), LogHistogram(), LogHistogram()
    for k, v in enumerate([3e-3, -1e-3, 0.2, 5e-4, 7.0]):
        (a if k % 2 else b).add(v)
        both.add(v)
    a.merge(b)
    np.testing.assert_array_equal(a.counts, both.counts)
    assert (a.count, a.max) == (both.count, both.max) == (5, 7.0)
    assert a.total == pytest.approx(both.total)
    with pytest.raises(ValueError, match="different bins"):
        a.merge(LogHistogram(per_decade=10))


def test_an_empty_histogram_and_bad_arguments():
    assert math.isnan(LogHistogram().quantile(0.5))
    with pytest.raises(ValueError, match="q must be"):
        LogHistogram().quantile(1.5)
    with pytest.raises(ValueError):
        LogHistogram(low=1.0, high=0.5)
