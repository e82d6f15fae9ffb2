"""The emulator's pacing plans (``radio_emulator/emulator/pacing.py``), driven with made-up
times: the order of a run's steps and each wait's deadline or due time."""

from __future__ import annotations

import pytest

from radio_emulator.emulator.pacing import (
    REALTIME_LEAD_S,
    AwaitEstimates,
    AwaitRow,
    Finish,
    StartSlot,
    Until,
    lockstep,
    realtime,
)

DEADLINE_S = 1.0


def drive(plan, times):
    """The steps of ``plan``, each done at the next of ``times`` [s]."""
    steps = [next(plan)]
    for now in times:
        try:
            steps.append(plan.send(now))
        except StopIteration:
            return steps
    raise AssertionError("the plan did not end")


def test_lockstep_waits_for_the_row_then_the_estimates_of_the_slot_before():
    steps = drive(lockstep(3, DEADLINE_S), [float(t) for t in range(20)])
    assert steps == [
        StartSlot(0),
        AwaitRow(0, 0.0 + DEADLINE_S),
        StartSlot(1),
        AwaitRow(1, 2.0 + DEADLINE_S),
        AwaitEstimates(0, 3.0 + DEADLINE_S),
        StartSlot(2),
        AwaitRow(2, 5.0 + DEADLINE_S),
        AwaitEstimates(1, 6.0 + DEADLINE_S),
        Finish(),
        AwaitEstimates(2, 8.0 + DEADLINE_S, final=True),
    ]


def test_each_lockstep_deadline_runs_from_the_end_of_the_step_before():
    plan = lockstep(2, 0.5)
    assert next(plan) == StartSlot(0)
    assert plan.send(10.25) == AwaitRow(0, 10.75)  # the clock went out at 10.25
    assert plan.send(10.3) == StartSlot(1)  # the row came early: no wait for the deadline
    assert plan.send(10.4) == AwaitRow(1, 10.9)
    assert plan.send(10.9) == AwaitEstimates(0, 11.4)  # the row was late: from then


def test_realtime_slots_are_due_a_slot_apart_from_a_lead_whatever_the_steps_took():
    start, slot_s = 100.0, 0.05
    late = [start + 7.0] * 20  # every step done long after: the due times do not move
    steps = drive(realtime(3, slot_s, DEADLINE_S, start), late)
    t0 = start + REALTIME_LEAD_S
    assert steps[:-1] == [
        Until(t0, 0),
        StartSlot(0),
        Until(t0 + slot_s, 1),
        StartSlot(1),
        Until(t0 + 2 * slot_s, 2),
        StartSlot(2),
        Until(t0 + 3 * slot_s),  # the final clock, due one slot after the last
        Finish(),
    ]
    assert steps[-1] == AwaitEstimates(2, start + 7.0 + DEADLINE_S, final=True)
    for step in steps:
        if isinstance(step, Until):
            assert step.due == pytest.approx(
                t0 + (step.slot if step.slot is not None else 3) * slot_s
            )
