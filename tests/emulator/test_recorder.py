"""The run recorder: the checks on an estimate, what a run keeps for its figures (the Fig. 4
snapshot, the time all links were first measured), the same whichever order the estimates
arrive in, as they do at the emulator."""

from __future__ import annotations

import random

import numpy as np
import pytest

from radio_emulator.evaluation.runs import RunRecorder
from radio_emulator.world.spec import RunSpec
from radio_emulator.world.trajectory import Trajectory
from rfloc_agent.wire.messages import Estimate, OutOfPlaceError

IDS = (1, 2, 3)
SLOT_S = 0.1  # not the default: the recorder must take the run's own slot length
SLOTS = 10


def spec() -> RunSpec:
    t = np.arange(SLOTS + 1) * SLOT_S
    xy = np.zeros((t.size, 3, 2))
    return RunSpec(Trajectory(IDS, t, xy), seed=0, duration_s=SLOTS * SLOT_S, slot_s=SLOT_S)


def truth() -> np.ndarray:
    """Slot k's truth: robot rows 0, 1, 2 hold (0, 1), (2, 3), (4, 5), plus 100 k."""
    return np.stack([np.arange(6.0).reshape(3, 2) + 100 * k for k in range(SLOTS)])


def estimate(src: int, slot: int, ids: tuple[int, ...], profile: str = "paper") -> Estimate:
    m = len(ids)
    pos = np.zeros((m, 2))
    pos[:, 0] = np.arange(m)
    cov = np.tile(np.eye(2), (m, 1, 1))
    return Estimate(src, slot, slot * SLOT_S, ids, pos, cov, profile)


PARTIAL = {1: (1, 3), 2: (1, 2), 3: (2, 3)}
"""What each robot estimates before it estimates the whole team."""


def stream() -> list[Estimate]:
    """Slots 0-9; every robot estimates the whole team from slot 6 on, robot 2 from slot 4."""
    out = []
    for slot in range(SLOTS):
        for src in IDS:
            full = slot >= 6 or (src == 2 and slot >= 4)
            out.append(estimate(src, slot, IDS if full else PARTIAL[src]))
    return out


def interleaved(events: list[Estimate], rng: random.Random) -> list[Estimate]:
    """The estimates of different robots in a random interleaving, each robot's in slot order
    (as one agent's link delivers them)."""
    queues = {src: [e for e in events if e.src == src] for src in IDS}
    out = []
    while any(queues.values()):
        out.append(queues[rng.choice([s for s, q in queues.items() if q])].pop(0))
    return out


def test_snapshot_and_all_links_are_known_answers_in_any_order():
    for seed in range(10):
        rec = RunRecorder(spec(), truth(), snapshot_slot=5)
        for est in interleaved(stream(), random.Random(seed)):
            rec.add(est)
        result = rec.result(SLOTS, wall_s=1.0)
        assert rec.all_links_measured_s == pytest.approx(6 * SLOT_S)
        est, snap_truth = rec.snapshot
        assert (est.src, est.slot, est.ids) == (1, 5, (1, 3))
        # the truth of the estimate's robots, in its ids order: rows 0 and 2 of slot 5
        np.testing.assert_array_equal(snap_truth, truth()[5][[0, 2]])
        assert result.estimates == len(stream()) and len(result.samples) == sum(
            len(e.ids) - 1 for e in stream()
        )
        assert result.simulated_s == pytest.approx(SLOTS * SLOT_S)


def test_no_slot_with_every_link_gives_none_and_the_snapshot_defaults_to_mid_run():
    rec = RunRecorder(spec(), truth())
    for est in stream()[:18]:  # slots 0-5
        rec.add(est)
    rec.result(6, 1.0)
    assert rec.all_links_measured_s is None
    assert rec.snapshot[0].slot == SLOTS // 2


def test_estimates_out_of_place_are_refused_and_change_nothing():
    rec = RunRecorder(spec(), truth())
    rec.add(estimate(2, 3, IDS))
    for bad, message in (
        (estimate(9, 3, (9, 1)), "out of place"),
        (estimate(2, SLOTS, IDS), "out of place"),
        (estimate(2, 3, IDS), "second estimate of robot 2 for slot 3"),
        (estimate(1, 3, (1, 7)), "names unknown robots"),
    ):
        with pytest.raises(OutOfPlaceError, match=message):
            rec.add(bad)
    assert rec.estimated(3) == {2} and rec.profiles == {"paper": 1}
    assert rec.result(SLOTS, 1.0).estimates == 1


def test_an_estimate_alone_counts_as_done_but_is_not_scored():
    rec = RunRecorder(spec(), truth(), keep_estimates=True)
    rec.add(Estimate.alone(3, 0, 0.0, "improved"))
    rec.add(estimate(1, 0, IDS, "improved"))
    assert rec.estimated(0) == {1, 3}
    result = rec.result(1, 0.1)
    assert result.estimates == 1 and [e.src for e in result.kept] == [1]
    assert rec.profiles == {"improved": 2}


def test_forgotten_slots_are_no_longer_waited_for():
    rec = RunRecorder(spec(), truth())
    rec.add(estimate(1, 2, IDS))
    rec.forget(2)
    assert rec.estimated(2) == set()


def test_truth_of_the_wrong_shape_is_refused():
    with pytest.raises(ValueError, match=r"truth_m must have shape \(10, 3, 2\)"):
        RunRecorder(spec(), truth()[:5])


def test_rows_after_the_warm_up_give_the_links_actual_errors():
    """Rows enter the links' actual error variances from LINK_WARMUP_S on; rows of robots or
    slots outside the run are ignored."""
    from radio_emulator.evaluation.scoring import LINK_WARMUP_S
    from rfloc_agent.wire.messages import Row

    slot_s, slots = 5.0, 4  # slots at 0, 5, 10, 15 s
    t = np.arange(slots + 1) * slot_s
    xy = np.zeros((t.size, 3, 2))
    xy[:, 1, 0] = 3.0  # robot 2 is 3 m from robot 1, always
    run = RunSpec(Trajectory(IDS, t, xy), seed=0, duration_s=slots * slot_s, slot_s=slot_s)
    rec = RunRecorder(run, xy[:slots])
    for slot, err in enumerate([9.0, 9.0, 0.5, -0.5]):  # large errors before the warm-up
        rec.add_row(Row(1, slot, IDS, [0.0, 3.0 + err, np.inf], [0.0, 0.1, np.inf]))
    rec.add_row(Row(7, 3, (7, 1), [0.0, 1.0], [0.0, 0.1]))  # not of the run
    rec.add_row(Row(1, slots, IDS, [0.0, 100.0, 0.0], [0.0, 0.1, np.inf]))  # after its end
    assert LINK_WARMUP_S == 10.0
    W = rec.links.variances()
    assert W[0, 1] == pytest.approx(0.25) and rec.links.count.sum() == 2


def test_the_scores_are_the_same_to_the_last_bit_in_any_order_of_arrival():
    """As two lockstep runs of one seed must give equal reports: the estimates of a slot
    arrive in whatever order the agents finish, and sums taken in arrival order would differ
    in their last bits."""
    rng = np.random.default_rng(20261221)
    events = []
    for est in stream():
        pos = rng.normal(size=est.pos_m.shape) * 3.0
        pos[est.ids.index(est.src)] = 0.0
        cov = np.tile(np.eye(2) * rng.uniform(0.1, 2.0), (len(est.ids), 1, 1))
        events.append(Estimate(est.src, est.slot, est.t, est.ids, pos, cov, est.profile))
    results = []
    for seed in range(6):
        rec = RunRecorder(spec(), truth(), keep_estimates=True)
        latest = dict.fromkeys(IDS, -1)
        for est in interleaved(events, random.Random(seed)):
            rec.add(est)
            latest[est.src] = est.slot
            # as the emulator does once every robot's estimate of a slot is in: two behind
            rec.forget(min(latest.values()) - 2)
        results.append(rec.result(SLOTS, 1.0))
    first = results[0]
    assert len(first.samples) > 0
    for other in results[1:]:
        for name in first.samples.__dataclass_fields__:
            a, b = getattr(first.samples, name), getattr(other.samples, name)
            assert a.tobytes() == b.tobytes(), name
        assert [(e.slot, e.src) for e in other.kept] == [(e.slot, e.src) for e in first.kept]
    assert (
        float(np.sum(first.samples.error_m)).hex()
        == float(np.sum(results[-1].samples.error_m)).hex()
    )
