"""What a run keeps for its figures (the Fig. 4 snapshot, the time all links were first
measured): the same whichever order the estimates arrive in, as they do at the emulator."""

from __future__ import annotations

import random

import numpy as np

from radio_emulator.simulation import Highlights
from rfloc_agent.messages import Estimate

IDS = (3, 1, 2)  # the truth arrays' order, deliberately not sorted
SLOT_S = 0.05


def estimate(src: int, slot: int, ids: tuple[int, ...]) -> Estimate:
    m = len(ids)
    return Estimate(src, slot, slot * SLOT_S, ids, np.zeros((m, 2)), np.zeros((m, 2, 2)), "paper")


def stream() -> list[tuple[Estimate, np.ndarray]]:
    """Slots 0-9; every robot estimates the whole team from slot 6 on, robot 2 from slot 4."""
    out = []
    for slot in range(10):
        truth = np.arange(6.0).reshape(3, 2) + 100 * slot
        for src in (1, 2, 3):
            full = slot >= 6 or (src == 2 and slot >= 4)
            ids = (1, 2, 3) if full else tuple(sorted({src, 1 if src != 1 else 2}))
            out.append((estimate(src, slot, ids), truth))
    return out


def interleaved(events: list, rng: random.Random) -> list:
    """The estimates of different robots in a random interleaving, each robot's in slot order
    (as one agent's link delivers them)."""
    queues = {src: [e for e in events if e[0].src == src] for src in (1, 2, 3)}
    out = []
    while any(queues.values()):
        out.append(queues[rng.choice([s for s, q in queues.items() if q])].pop(0))
    return out


def test_snapshot_and_all_links_are_known_answers_in_any_order():
    for seed in range(10):
        h = Highlights(IDS, first=1, snapshot_slot=5, slot_s=SLOT_S)
        for est, truth in interleaved(stream(), random.Random(seed)):
            h.add(est, truth)
        assert h.all_links_measured_s == 6 * SLOT_S
        est, truth = h.snapshot
        assert (est.src, est.slot, est.ids) == (1, 5, (1, 2))
        # the truth of the estimate's robots in its ids order: ids (1, 2) are rows 1, 2 of IDS
        np.testing.assert_array_equal(truth, np.arange(6.0).reshape(3, 2)[[1, 2]] + 500)


def test_no_slot_with_every_link_gives_none():
    h = Highlights(IDS, first=1, snapshot_slot=0, slot_s=SLOT_S)
    for est, truth in stream()[:12]:  # slots 0-3
        h.add(est, truth)
    assert h.all_links_measured_s is None
    assert h.snapshot[0].slot == 0
