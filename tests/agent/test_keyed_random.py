import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rfloc_agent.estimator import keyed_random as kr

KEYS = st.tuples(*[st.integers(0, 2**40)] * 4)


@given(KEYS, st.integers(1, 50))
def test_vector_uniforms_equal_scalar_first_value_bit_for_bit(key, size):
    assert kr.uniforms(key, size)[0] == kr.uniform(*key)


@given(KEYS)
def test_vector_normal_equals_scalar_normal_bit_for_bit(key):
    assert kr.normals(key, 3)[0] == kr.normal(*key)


@given(KEYS, st.integers(1, 40))
def test_prefix_property(key, size):
    """The first values of a longer stream are the shorter stream: draws never depend on size."""
    np.testing.assert_array_equal(kr.normals(key, size), kr.normals(key, size + 7)[:size])


def test_draws_depend_on_every_key_element():
    base = (7, 100, 1, 2, int(kr.DrawKind.BROADCAST_RSSI))
    values = {kr.uniform(*base)}
    for k in range(len(base)):
        changed = list(base)
        changed[k] += 1
        values.add(kr.uniform(*changed))
    assert len(values) == len(base) + 1


def test_order_of_key_elements_matters():
    assert kr.uniform(1, 2) != kr.uniform(2, 1)


def test_normal_moments_over_many_keys():
    """Mean 0 and variance 1 within 5 standard errors over 40 000 independent streams."""
    n = 40_000
    z = np.array([kr.normal(3, k, 1, 2, 5) for k in range(n)])
    assert abs(z.mean()) < 5 / np.sqrt(n)
    assert abs(z.var() - 1.0) < 5 * np.sqrt(2 / n)
    big = kr.normals((9, 9), 200_000)
    assert abs(big.mean()) < 5 / np.sqrt(big.size)
    assert abs(big.var() - 1.0) < 5 * np.sqrt(2 / big.size)


def test_uniforms_are_in_unit_interval_and_flat():
    u = kr.uniforms((1, 2, 3), 100_000)
    assert u.min() >= 0.0 and u.max() < 1.0
    counts = np.histogram(u, bins=10, range=(0, 1))[0]
    expected = u.size / 10
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 30.0  # chi-square, 9 dof: p < 1e-3 above 27.9


def test_negative_key_is_rejected():
    with pytest.raises(ValueError, match="non-negative"):
        kr.stream_id(1, -2)
