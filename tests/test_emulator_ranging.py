"""The emulator's ranging service without processes: which queries it answers, holds or refuses.

Agents send their ranging query one slot early; the emulator holds it and answers as the slot
starts, with the same exchange (geometry and draws of that slot) as a query sent in the slot.
"""

from __future__ import annotations

import pytest

from radio_emulator.runtime import QUERY, EmulatorRuntime
from radio_emulator.scenarios import build_runs
from radio_emulator.trajectory import separation_m
from rfloc_agent import protocol
from rfloc_agent.messages import RangeQuery, RangeReply


class FakeQuery:
    """Stands in for a ``zenoh.Query``: records replies and whether it was ended."""

    class _Bytes:
        def __init__(self, data: bytes) -> None:
            self._data = data

        def to_bytes(self) -> bytes:
            return self._data

    def __init__(self, slot: int) -> None:
        self.payload = self._Bytes(protocol.encode(RangeQuery(slot)))
        self.replies: list[bytes] = []
        self.ended = False

    def reply(self, key: str, payload: bytes) -> None:
        assert not self.ended, "reply after the query ended"
        self.replies.append(payload)

    def __enter__(self) -> FakeQuery:
        return self

    def __exit__(self, *_) -> None:
        self.ended = True


@pytest.fixture
def emulator() -> EmulatorRuntime:
    rt = EmulatorRuntime(None, build_runs("paper", 1, 2.0, seed=4)[0], protocol.Keys("t"))
    rt.live = set(rt.team)
    return rt


def ask(rt: EmulatorRuntime, slot: int, src: int | None = None) -> FakeQuery:
    src = rt.schedule.owner(slot) if src is None else src
    q = FakeQuery(slot)
    rt._handle(QUERY, rt.keys.range(src, rt.schedule.ranging_target(slot)), None, q)
    return q


def expected_reply(rt: EmulatorRuntime, slot: int) -> list[RangeReply]:
    src, dst = rt.schedule.owner(slot), rt.schedule.ranging_target(slot)
    d = separation_m(rt.truth[slot], rt._index[src], rt._index[dst])
    result = rt.channel.ranging(slot, src, dst, d)
    return [] if result is None else [RangeReply(slot, src, dst, *result)]


def replies(rt: EmulatorRuntime, q: FakeQuery, slot: int) -> list[RangeReply]:
    src, dst = rt.schedule.owner(slot), rt.schedule.ranging_target(slot)
    return [protocol.decode_range_reply(p, src, dst) for p in q.replies]


def test_a_query_sent_one_slot_early_is_held_and_answered_as_its_slot_starts(emulator):
    rt = emulator
    answered = 0
    for slot in range(1, 30):
        rt.slot = slot - 1
        early = ask(rt, slot)
        assert not early.ended and not early.replies  # held while the previous slot runs
        rt.slot = slot
        rt._answer_held_queries(slot)
        in_slot = ask(rt, slot)  # a query sent in the slot gets the same exchange
        assert early.ended and in_slot.ended
        want = expected_reply(rt, slot)
        assert replies(rt, early, slot) == replies(rt, in_slot, slot) == want
        answered += bool(want)
    assert 0 < answered < 29  # both delivered and lost exchanges were seen
    assert rt.drops.total == 0


def test_queries_out_of_turn_are_refused_and_counted(emulator):
    rt = emulator
    rt.slot = 10
    too_early = ask(rt, 12)
    not_owner = ask(rt, 11, src=rt.schedule.owner(12))
    stale = ask(rt, 9)
    for q in (too_early, not_owner, stale):
        assert q.ended and not q.replies
    assert rt.drops.total == 3 and not rt._held_queries


def test_held_queries_end_without_reply_when_their_slot_never_comes(emulator):
    rt = emulator
    rt.slot = rt.slots - 1
    after_last = ask(rt, rt.slots)  # well-formed: the owner cannot know the run ends
    assert after_last.ended and not after_last.replies and rt.drops.total == 0
    rt.slot = 5
    held = ask(rt, 6)
    rt._answer_held_queries(None)  # the run stops
    assert held.ended and not held.replies and not rt._held_queries
