"""In-process simulator: the agent and emulator cores wired together without Zenoh (DESIGN 1).

This is the reference that the distributed system must reproduce exactly (DESIGN 7). Per slot
``k`` (paper Fig. 2), in this order:

1. every agent starts the slot (predicts its ranging EKFs to ``t = k * slot_s``);
2. the slot's owner ranges its round-robin target: with probability ``delivery`` it gets ToF and
   RSSI, otherwise nothing;
3. the owner builds its row and broadcasts it; each other robot receives it with probability
   ``delivery``, with the RSSI it measures;
4. every agent finishes the slot and produces its estimate, scored against the truth of slot ``k``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from radio_emulator.channel import Channel, ChannelConfig
from radio_emulator.runs import RunRecorder, RunResult, RunSpec
from radio_emulator.trajectory import Trajectory, separation_m
from rfloc_agent.config import AgentConfig
from rfloc_agent.core import AgentCore
from rfloc_agent.messages import Estimate
from rfloc_agent.tdma import SLOT_S, Schedule


class Simulation:
    """A team of :class:`AgentCore` objects driven by the emulated channel, slot by slot.

    Parameters
    ----------
    trajectory : Trajectory
        Ground truth; its ids are the team.
    agent_config : AgentConfig
    channel_config : ChannelConfig
    seed : int
        Seed of the channel and of every agent's Monte-Carlo draws.
    slot_s : float
        TDMA slot [s].
    """

    def __init__(
        self,
        trajectory: Trajectory,
        agent_config: AgentConfig | None = None,
        channel_config: ChannelConfig | None = None,
        seed: int = 0,
        slot_s: float = SLOT_S,
    ) -> None:
        self.trajectory = trajectory
        self.schedule = Schedule(trajectory.ids, slot_s)
        self.channel = Channel(channel_config, seed)
        self.agents = {
            rid: AgentCore(rid, trajectory.ids, agent_config, seed=seed, slot_s=slot_s)
            for rid in self.schedule.team
        }
        self._index = {rid: k for k, rid in enumerate(trajectory.ids)}

    def truth(self, slots: int) -> NDArray[np.float64]:
        """Ground truth of slots ``0 .. slots - 1``, shape (slots, n, 2) [m]."""
        return self.trajectory.at_slots(slots, self.schedule.slot_s)

    def step(
        self, slot: int, truth: NDArray[np.float64] | None = None
    ) -> tuple[list[Estimate], NDArray[np.float64]]:
        """Run slot ``slot``; returns every agent's estimate and the slot's truth (n, 2) [m].

        ``truth`` may be given (from :meth:`truth`) to save the interpolation.
        """
        t = self.schedule.slot_time(slot)
        if truth is None:
            truth = self.trajectory.positions_at(t)
        for agent in self.agents.values():
            agent.start_slot(slot, t)
        owner = self.schedule.owner(slot)
        target = self.schedule.ranging_target(slot)
        i_owner = self._index[owner]

        def distance(rid: int) -> float:
            return separation_m(truth, i_owner, self._index[rid])

        exchange = self.channel.ranging(slot, owner, target, distance(target))
        if exchange is not None:
            self.agents[owner].on_range(target, *exchange)
        row = self.agents[owner].own_row()
        for rid, agent in self.agents.items():
            if rid == owner:
                continue
            rssi = self.channel.broadcast(slot, owner, rid, distance(rid))
            if rssi is not None:
                agent.on_row(row, rssi)
        estimates = [e for e in (a.finish_slot() for a in self.agents.values()) if e is not None]
        return estimates, truth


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
        Configurations (defaults: paper profile, paper channel).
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
    sim = Simulation(
        spec.trajectory, agent_config, channel_config, seed=spec.seed, slot_s=spec.slot_s
    )
    slots = spec.slots
    if slots < 1:
        raise ValueError(f"duration {spec.duration_s} s is shorter than one slot")
    snapshot_slot = None if snapshot_s is None else round(snapshot_s / spec.slot_s)
    start = time.perf_counter()
    truths = sim.truth(slots)
    recorder = RunRecorder(spec, truths, snapshot_slot, keep_estimates)
    for slot in range(slots):
        estimates, _ = sim.step(slot, truths[slot])
        for est in estimates:
            recorder.add(est)
        recorder.forget(slot)
        if progress is not None and (slot % 200 == 199 or slot == slots - 1):
            progress(200 if slot % 200 == 199 else slot % 200 + 1)
    return recorder.result(slots, time.perf_counter() - start)
