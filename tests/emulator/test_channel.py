"""The emulated channel matches Eq. 18-20 and the delivery probability."""

import math

import numpy as np
import pytest

from radio_emulator.world.channel import Channel, ChannelConfig, quantise_rssi
from rfloc_agent.estimator.keyed_random import DrawKind

N = 40_000
Z = 5.0  # statistical tolerance in standard errors


def test_tof_error_mean_and_variance_match_eq20():
    ch = Channel(ChannelConfig(), seed=3)
    d = 7.0
    err = np.array([ch.tof_m(k, 1, 2, d) - d for k in range(N)])
    mean = 0.3842 * math.sqrt(0.4)
    assert abs(err.mean() - mean) < Z * math.sqrt(0.4 / N)
    assert abs(err.var() - 0.4) < Z * 0.4 * math.sqrt(2 / N)


def test_rssi_levels_are_on_the_2db_grid_within_limits():
    ch = Channel(ChannelConfig(), seed=4)
    values = np.array(
        [
            ch.rssi_dbm(k, 1, 2, d, DrawKind.BROADCAST_RSSI)
            for k, d in enumerate(np.geomspace(0.05, 5000, N))
        ]
    )
    assert values.min() >= -97 and values.max() <= -35
    np.testing.assert_array_equal(np.mod(values + 35, 2), 0)
    assert (values == -35).any() and (values == -97).any()  # both clip limits are reached


@pytest.mark.parametrize(
    "rho, expected",
    [
        (-30.0, -35.0),
        (-35.9, -35.0),
        (-36.1, -37.0),
        (-40.0, -41.0),
        (-39.0, -39.0),
        (-96.9, -97.0),
        (-150.0, -97.0),
    ],
)
def test_quantisation_known_answers(rho, expected):
    """Eq. 18: -2 round(clip(-(rho + 35)/2, 0, 31)) - 35, halves away from zero."""
    assert quantise_rssi(rho, ChannelConfig()) == expected


def test_rssi_mean_follows_eq19_where_not_clipped():
    ch = Channel(ChannelConfig(), seed=5)
    d = 10.0
    values = np.array([ch.rssi_dbm(k, 1, 2, d, DrawKind.BROADCAST_RSSI) for k in range(N)])
    expected = -39.6955 - 10 * 1.1558 * math.log10(d)
    sd = math.sqrt(20.0 + 4 / 12)
    assert abs(values.mean() - expected) < Z * sd / math.sqrt(N)
    assert values.var() == pytest.approx(20.0 + 4 / 12, rel=0.05)


def test_delivery_rate():
    ch = Channel(ChannelConfig(delivery=0.94), seed=6)
    got = np.mean([ch.broadcast(k, 1, 2, 5.0) is not None for k in range(N)])
    assert abs(got - 0.94) < Z * math.sqrt(0.94 * 0.06 / N)
    ranged = np.mean([ch.ranging(k, 1, 2, 5.0) is not None for k in range(N)])
    assert abs(ranged - 0.94) < Z * math.sqrt(0.94 * 0.06 / N)


def test_broadcast_deliveries_are_independent_per_receiver():
    ch = Channel(ChannelConfig(delivery=0.5), seed=7)
    a = np.array([ch.broadcast(k, 1, 2, 5.0) is not None for k in range(N)])
    b = np.array([ch.broadcast(k, 1, 3, 5.0) is not None for k in range(N)])
    assert abs(np.corrcoef(a, b)[0, 1]) < Z / math.sqrt(N)


def test_draws_are_keyed_not_sequential():
    ch = Channel(seed=8)
    forward = [ch.ranging(k, 1, 2, 4.0) for k in range(50)]
    backward = [ch.ranging(k, 1, 2, 4.0) for k in reversed(range(50))][::-1]
    assert forward == backward
    assert Channel(seed=9).ranging(3, 1, 2, 4.0) != Channel(seed=8).ranging(3, 1, 2, 4.0)


@pytest.mark.parametrize("kwargs", [{"delivery": 1.5}, {"tof_var_m2": -1.0}])
def test_bad_config(kwargs):
    with pytest.raises(ValueError):
        ChannelConfig(**kwargs)
