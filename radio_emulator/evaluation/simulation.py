"""In-process simulator: the agent cores and the emulator's medium wired together in one
process, without Zenoh or msgpack (docs/design.md §1).

This is the reference that the distributed system must reproduce exactly (docs/design.md §7).
Per slot ``k`` (paper Fig. 2), in this order:

1. the medium starts the slot; every agent starts it too (predicts its ranging EKFs to
   ``t = k * slot_s``);
2. the slot's owner ranges its target: with probability ``delivery`` it gets ToF and RSSI,
   otherwise nothing (:meth:`Medium.exchange`). The owner chose the target at the end of slot
   ``k - 2``, where a distributed agent sends its query one slot early (``docs/design.md``
   §2); in slots 0 and 1 it is the round-robin target;
3. the owner builds its row and broadcasts it; each other robot receives it with probability
   ``delivery``, with the RSSI it measures (:meth:`Medium.deliveries`);
4. every agent finishes the slot and produces its estimate, scored against the truth of slot
   ``k`` (:class:`RunRecorder`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from radio_emulator.evaluation.runs import RunRecorder, RunResult
from radio_emulator.world.channel import ChannelConfig
from radio_emulator.world.medium import Medium
from radio_emulator.world.spec import RunSpec
from rfloc_agent.estimator.core import AgentCore
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.wire.messages import Estimate, Row


class Simulation:
    """A team of :class:`AgentCore` objects driven by the emulated medium, slot by slot.

    Parameters
    ----------
    spec : RunSpec
        Trajectory (its ids are the team), seed of the channel and of every agent's keyed
        draws, duration and slot length.
    agent_config : AgentConfig, optional
    channel_config : ChannelConfig, optional

    Attributes
    ----------
    medium : Medium
        The emulated world; every robot has a live agent.
    agents : dict of int to AgentCore
        One estimator per robot, in team order.
    row : Row or None
        The row broadcast in the latest slot.
    """

    def __init__(
        self,
        spec: RunSpec,
        agent_config: AgentConfig | None = None,
        channel_config: ChannelConfig | None = None,
    ) -> None:
        self.spec = spec
        ids = spec.trajectory.ids
        self.medium = Medium(spec, channel_config, live=ids)
        self.schedule = self.medium.schedule
        self.agents = {
            rid: AgentCore(rid, ids, agent_config, seed=spec.seed, slot_s=spec.slot_s)
            for rid in self.schedule.team
        }
        self.row: Row | None = None
        self._targets: dict[int, int] = {}
        """Targets chosen for the next two slots, by slot."""

    def step(self, slot: int) -> list[Estimate]:
        """Run slot ``slot`` (the next one); returns every agent's estimate of it."""
        medium = self.medium
        clock, _ = medium.start_slot(slot)
        for agent in self.agents.values():
            agent.start_slot(slot, clock.t)
        owner = self.agents[clock.owner]
        target = self._targets.pop(slot, None)
        if target is None:
            target = self.schedule.ranging_target(slot)
        reply = medium.exchange(slot, clock.owner, target)
        if reply is not None:
            owner.on_range(target, reply.tof_m, reply.rssi_dbm)
        row = self.row = owner.own_row()
        for rid, rssi in medium.deliveries(row):
            self.agents[rid].on_row(row, rssi)
        estimates = [e for e in (a.finish_slot() for a in self.agents.values()) if e is not None]
        ahead = slot + 2
        target = self.agents[self.schedule.owner(ahead)].ranging_target(ahead)
        assert target is not None
        self._targets[ahead] = target
        return estimates


def run(
    spec: RunSpec,
    agent_config: AgentConfig | None = None,
    channel_config: ChannelConfig | None = None,
    keep_estimates: bool = False,
    progress: Callable[[int], None] | None = None,
    snapshot_s: float | None = None,
) -> RunResult:
    """Simulate one run and score every estimate.

    Parameters
    ----------
    spec : RunSpec
    agent_config, channel_config
        Configurations (defaults: the default profile, the paper's channel).
    keep_estimates : bool
        Keep every estimate in the result (for comparisons with the distributed run).
    progress : callable, optional
        Called with the number of slots done since the last call.
    snapshot_s : float, optional
        Time of the snapshot estimate kept for plots (default: the middle of the run).

    Returns
    -------
    RunResult
    """
    slots = spec.slots
    if slots < 1:
        raise ValueError(f"duration {spec.duration_s} s is shorter than one slot")
    snapshot_slot = None if snapshot_s is None else round(snapshot_s / spec.slot_s)
    start = time.perf_counter()
    sim = Simulation(spec, agent_config, channel_config)
    recorder = RunRecorder(spec, sim.medium.truth_m, snapshot_slot, keep_estimates)
    for slot in range(slots):
        for est in sim.step(slot):
            recorder.add(est)
        recorder.add_row(sim.row)
        recorder.forget(slot)
        if progress is not None and (slot % 200 == 199 or slot == slots - 1):
            progress(200 if slot % 200 == 199 else slot % 200 + 1)
    return recorder.result(slots, time.perf_counter() - start)
