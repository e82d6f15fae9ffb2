"""One agent per robot (``docs/design.md`` §2.1), sans I/O.

An agent that finds another session's token for its robot at start does not start (the
runtime's check). A token that appears later is logged as an error; only when it appears within
:data:`CLAIM_WINDOW_S` of this agent's own (two agents started at once, neither seeing the
other) does the one with the larger session id yield (status 2), so that a token forged later
can make no running agent stop.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from rfloc_agent.session.actions import Action, Log, Stop

CLAIM_WINDOW_S = 2.0
"""Two agents of one robot whose tokens appear within this time of each other started at
once, neither seeing the other [s]; the one with the larger session id yields."""


@dataclass
class RobotClaim:
    """This agent's claim on its robot against other agents' liveliness tokens.

    Parameters
    ----------
    robot_id : int
    session_id : str
        This agent's Zenoh session id (hex), to tell its own token from another agent's.
    """

    robot_id: int
    session_id: str = ""
    yielded: bool = field(default=False, init=False)
    """This agent gave way to another (it must stop)."""

    def __post_init__(self) -> None:
        self._rivals: set[str] = set()
        self._declared_s: float | None = None
        """When this agent's own token was declared (monotonic [s])."""

    def declared(self, now_s: float) -> None:
        """This agent's own liveliness token was declared at ``now_s`` (monotonic [s])."""
        self._declared_s = now_s

    def seen(self, session_id: str, received_s: float = 0.0) -> list[Action]:
        """A token of an agent of this robot, of Zenoh session ``session_id``, received at
        ``received_s`` (monotonic [s]): an error to log, or this agent's :class:`Stop`."""
        if session_id == self.session_id or session_id in self._rivals or self.yielded:
            return []
        self._rivals.add(session_id)
        me = self.robot_id
        declared = self._declared_s
        race = declared is not None and received_s - declared <= CLAIM_WINDOW_S
        if race and _session_order(self.session_id) > _session_order(session_id):
            self.yielded = True
            return [
                Stop(
                    2,
                    f"another agent claims robot {me} (session {session_id}); this one "
                    f"(session {self.session_id}) yields",
                )
            ]
        return [
            Log(
                logging.ERROR,
                f"another agent claims robot {me} (session {session_id}); it should yield to "
                f"this one (session {self.session_id})",
            )
        ]

    def gone(self, session_id: str) -> None:
        """A token of an agent of this robot went away."""
        self._rivals.discard(session_id)


def _session_order(session_id: str) -> int:
    """A Zenoh session id (hex) as a number, to order two agents of one robot."""
    try:
        return int(session_id, 16)
    except ValueError:
        return -1
