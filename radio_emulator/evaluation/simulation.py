"""In-process simulator: the team's agent sessions and the emulator's medium wired together in
one process by the in-memory link, without Zenoh or msgpack (docs/design.md §1, §7).

This is the reference that the distributed system must reproduce exactly (docs/design.md §7),
and it runs the same code as the agents' processes: each robot is an
:class:`~rfloc_agent.session.agent.AgentSession` around its :class:`AgentCore`, and
:class:`~radio_emulator.evaluation.link.LockstepLink` carries their actions as the lockstep
emulator does. Per slot ``k`` (paper Fig. 2), in this order:

1. ``clock(k)`` reaches every agent: it publishes its estimate of slot ``k - 1`` and starts
   slot ``k`` (predicts its ranging EKFs to ``t = k * slot_s``);
2. the slot's owner ranges its target: with probability ``delivery`` it gets ToF and RSSI,
   otherwise nothing (:meth:`Medium.range_query`). The owner chose the target at the end of
   slot ``k - 2`` and sent its query then, one slot early (``docs/design.md`` §2); in slots 0
   and 1 it is the round-robin target;
3. the owner builds its row and broadcasts it; each other robot receives it with probability
   ``delivery``, with the RSSI it measures (:meth:`Medium.deliveries`);
4. at ``clock(k + 1)`` (or the final clock) every agent finishes slot ``k`` and publishes its
   estimate, scored against the truth of slot ``k`` (:class:`RunRecorder`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from radio_emulator.evaluation.link import LockstepLink
from radio_emulator.evaluation.runs import RunRecorder, RunResult
from radio_emulator.world.channel import ChannelConfig
from radio_emulator.world.medium import Medium
from radio_emulator.world.spec import RunSpec
from rfloc_agent.estimator.core import AgentCore
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.session.agent import AgentSession
from rfloc_agent.wire.messages import Estimate, Row


class Simulation:
    """A team of agent sessions driven by the emulated medium over the in-memory link, slot
    by slot.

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
    sessions : dict of int to AgentSession
        One session per robot, in team order.
    link : LockstepLink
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
        config = AgentConfig() if agent_config is None else agent_config
        self.sessions = {
            rid: AgentSession(rid, config, spec.seed, slot_s=spec.slot_s, exit_at_end=True)
            for rid in self.schedule.team
        }
        self.link = LockstepLink(self.medium, self.sessions)

    @property
    def agents(self) -> dict[int, AgentCore]:
        """Each robot's estimator of the run (from its first slot to the final clock)."""
        return {rid: s.core for rid, s in self.sessions.items() if s.core is not None}

    @property
    def row(self) -> Row | None:
        """The row broadcast in the latest slot."""
        return self.link.row

    def step(self, slot: int) -> list[Estimate]:
        """Run slot ``slot`` (the next one); returns every agent's estimate of the slot before
        (those with team mates: a robot that cannot estimate yet publishes itself alone)."""
        return [e for e in self.link.slot(slot) if len(e.ids) > 1]

    def finish(self) -> list[Estimate]:
        """End the run; returns every agent's estimate of its last slot."""
        return [e for e in self.link.finish() if len(e.ids) > 1]

    def estimates(self) -> list[Estimate]:
        """Run the whole run from its first slot; returns every estimate with team mates,
        slot by slot."""
        out = []
        for slot in range(self.spec.slots):
            out.extend(self.step(slot))
        return out + self.finish()


def run(
    spec: RunSpec,
    agent_config: AgentConfig | None = None,
    channel_config: ChannelConfig | None = None,
    keep_estimates: bool = False,
    progress: Callable[[int], None] | None = None,
    snapshot_s: float | None = None,
    on_row: Callable[[Row], None] | None = None,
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
    on_row : callable, optional
        Called with the row broadcast in each slot (its exchange included): what an
        estimator beside the team's would hear of the air.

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
        for est in sim.step(slot):  # of slot - 1
            recorder.add(est)
        recorder.add_row(sim.row)
        if on_row is not None and sim.row is not None and sim.row.slot == slot:
            on_row(sim.row)
        recorder.forget(slot - 1)
        if progress is not None and (slot % 200 == 199 or slot == slots - 1):
            progress(200 if slot % 200 == 199 else slot % 200 + 1)
    for est in sim.finish():
        recorder.add(est)
    return recorder.result(slots, time.perf_counter() - start)
