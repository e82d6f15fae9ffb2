"""The in-process simulator: deterministic, seed-dependent, every agent estimating."""

import numpy as np

from radio_emulator.evaluation.simulation import Simulation
from radio_emulator.world.arena import cyberrescue_arena, generate_trajectory
from radio_emulator.world.scenarios import build_runs
from radio_emulator.world.spec import RunSpec
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.wire.tdma import SLOT_S


def _run(seed, slots=300):
    tr = generate_trajectory(cyberrescue_arena("2"), 5, slots * SLOT_S, seed=seed)
    sim = Simulation(RunSpec(tr, seed, slots * SLOT_S))
    return [sim.step(k) for k in range(slots)]


def test_improved_simulation_is_finite_and_deterministic():
    spec = build_runs("paper", 1, 20.0, seed=4)[0]

    def estimates():
        sim = Simulation(spec, AgentConfig(profile="improved"))
        out = []
        for k in range(400):
            out.extend(sim.step(k))
        return out

    a, b = estimates(), estimates()
    assert len(a) == len(b) > 1500
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.pos_m, y.pos_m) and np.array_equal(x.cov_m2, y.cov_m2)
        assert np.all(np.isfinite(x.pos_m)) and np.all(np.isfinite(x.cov_m2))


def test_simulation_is_deterministic_and_seed_dependent():
    a, b, c = _run(4), _run(4), _run(5)
    flat = [(e.src, e.slot) for slot in a for e in slot]
    assert flat == [(e.src, e.slot) for slot in b for e in slot]
    for ea, eb in zip((e for s in a for e in s), (e for s in b for e in s), strict=True):
        np.testing.assert_array_equal(ea.pos_m, eb.pos_m)
        np.testing.assert_array_equal(ea.cov_m2, eb.cov_m2)
    last_a, last_c = a[-1][0], c[-1][0]
    assert not np.array_equal(last_a.pos_m, last_c.pos_m)


def test_every_agent_estimates_every_slot_once_links_are_known():
    slots = _run(6, slots=200)
    for k, estimates in enumerate(slots[40:], start=40):
        assert sorted(e.src for e in estimates) == [1, 2, 3, 4, 5], k
        for e in estimates:
            assert e.ids == (1, 2, 3, 4, 5)
            assert np.all(np.isfinite(e.pos_m)) and np.all(np.isfinite(e.cov_m2))
            i = e.ids.index(e.src)
            np.testing.assert_array_equal(e.pos_m[i], [0.0, 0.0])
