"""Who takes part in an emulator's run, from liveliness tokens, sans I/O (``docs/design.md``
§2.1): each robot's agents, two agents claiming one robot, and other emulators on the team.

The runtime hands each token's appearance or departure to :class:`Membership` and logs what
it returns; the medium (:class:`~radio_emulator.world.medium.Medium`) keeps which robots are
live.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import dataclass, field

from radio_emulator.world.medium import Medium
from rfloc_agent.wire.messages import format_run

OTHER_EMULATORS_KEPT = 64
"""How many other emulators' runs are remembered, to report each once (a forger of many runs
makes it report again, not grow)."""

Note = tuple[int, str]
"""Something to log: a :mod:`logging` level and the message."""


@dataclass
class Membership:
    """The agents and other emulators seen on a run's team.

    Parameters
    ----------
    medium : Medium
        The run's medium: robots join it when their first agent appears and leave it when
        their last one goes.
    run : int
        This emulator's run.
    """

    medium: Medium
    run: int
    claims: dict[int, set[str]] = field(default_factory=lambda: defaultdict(set))
    """Robot -> the Zenoh sessions of its live agents (more than one: an error)."""

    def __post_init__(self) -> None:
        self._emulators: set[int] = set()

    def agent_appeared(self, rid: int, session: str) -> list[Note]:
        """The token of an agent of robot ``rid`` (Zenoh session ``session``) appeared.

        Raises
        ------
        OutOfPlaceError
            If ``rid`` is not in the team (the token changes nothing).
        """
        joined = self.medium.agent_up(rid)
        claims = self.claims[rid]
        claims.add(session)
        if joined:
            return [(logging.INFO, f"robot {rid} joined")]
        if len(claims) > 1:
            return [
                (
                    logging.ERROR,
                    f"two agents claim robot {rid}: sessions {', '.join(sorted(claims))} "
                    "(the later one should yield)",
                )
            ]
        return []

    def agent_left(self, rid: int, session: str) -> list[Note]:
        """The token of an agent of robot ``rid`` (session ``session``) went away."""
        claims = self.claims.get(rid)
        if claims is None or session not in claims:
            return []  # a token this emulator never saw appear
        claims.discard(session)
        if not self.medium.agent_down(rid):
            return []
        # after the final clock, agents leaving is the normal end of the run
        return [(logging.INFO if self.medium.ended else logging.WARNING, f"robot {rid} left")]

    def emulator_appeared(self, run: int) -> list[Note]:
        """The token of the emulator of run ``run`` appeared: an error, once, if it is not
        this one."""
        if run == self.run or run in self._emulators:
            return []
        if len(self._emulators) < OTHER_EMULATORS_KEPT:
            self._emulators.add(run)
        return [
            (
                logging.ERROR,
                f"another emulator (run {format_run(run)}) publishes on the team of this one "
                f"(run {format_run(self.run)})",
            )
        ]
