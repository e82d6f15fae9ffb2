"""TDMA schedule (docs/design.md §2; paper section 4.2).

Slot ``k`` lasts ``slot_s`` (50 ms) and belongs to the robot at position ``k mod n`` of the team
list (ids sorted ascending). In its own slot a robot ranges one team mate and then broadcasts its
row. Which mate is the ranging schedule's choice (:data:`RANGING_SCHEDULES`): ``round-robin`` (the
paper's) takes the others in ascending id order, the next one each time the robot's slot comes;
``neediest`` takes the mate whose link is the most uncertain, ties broken in round-robin order;
``auto`` (the ``improved`` profile's) is round robin in teams of fewer than
:data:`AUTO_NEEDIEST_FROM` robots and neediest from there on (:func:`resolve_schedule`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

SLOT_S = 0.05
"""Default TDMA slot length [s]."""

RANGING_SCHEDULES: tuple[str, ...] = ("round-robin", "neediest", "auto")
"""Ways of choosing whom the slot's owner ranges (:meth:`Schedule.ranging_target`,
:meth:`Schedule.neediest_target`, :func:`resolve_schedule`)."""

AUTO_NEEDIEST_FROM = 10
"""Team size from which ``auto`` ranges the neediest link instead of round robin. Round robin
ranges a pair once every ``n (n - 1)`` slots: 1 s at 5 robots, 4.5 s at 10, 19 s at 20, against
the about 3 s in which the robots' relative motion decorrelates. Measured (``docs/design.md``
§10): neediest is the more accurate from 10 robots on (3 x 120 s, seeds 1 and 300: 0.88 / 0.93
against 0.96 / 0.95 m at 10, 1.16 / 1.17 against 1.28 / 1.35 m at 15, 1.53 / 1.60 against
1.65 / 1.72 m at 20) and the less accurate at 5 (paper scenario 0.62 against 0.61 m, MR.CLAM 6
0.61 against 0.59 m)."""


RANGING_SCHEDULES_HELP = (
    "round-robin, neediest (the mate whose link is the most uncertain) or auto (round robin in "
    f"teams of fewer than {AUTO_NEEDIEST_FROM} robots, neediest from {AUTO_NEEDIEST_FROM} on); "
    "default: the profile's (paper round-robin, improved auto)"
)
"""What the schedules are, for the command lines' ``--ranging-schedule``."""


def resolve_schedule(schedule: str, n: int) -> str:
    """The schedule a team of ``n`` robots ranges by: ``round-robin`` or ``neediest`` (``auto``
    resolved by :data:`AUTO_NEEDIEST_FROM`)."""
    if schedule == "auto":
        return "neediest" if n >= AUTO_NEEDIEST_FROM else "round-robin"
    return schedule


@dataclass(frozen=True)
class Schedule:
    """The TDMA schedule of one team.

    Parameters
    ----------
    team : tuple of int
        Robot ids; stored sorted ascending.
    slot_s : float
        Slot length [s].
    """

    team: tuple[int, ...]
    slot_s: float = SLOT_S

    def __post_init__(self) -> None:
        team = tuple(sorted(int(i) for i in self.team))
        if len(team) < 2:
            raise ValueError(f"a team needs at least 2 robots, got {len(team)}")
        if len(set(team)) != len(team):
            raise ValueError(f"robot ids must be unique, got {team}")
        if not self.slot_s > 0:
            raise ValueError(f"slot_s must be positive, got {self.slot_s}")
        object.__setattr__(self, "team", team)

    @property
    def n(self) -> int:
        """Team size."""
        return len(self.team)

    def slot_time(self, slot: int) -> float:
        """Virtual time of slot ``slot`` [s]: ``slot * slot_s``."""
        return slot * self.slot_s

    def owner(self, slot: int) -> int:
        """Id of the robot that transmits in slot ``slot``."""
        return self.team[slot % self.n]

    def ranging_target(self, slot: int) -> int:
        """Id of the robot that the owner of slot ``slot`` ranges in that slot."""
        owner_index = slot % self.n
        others = self.team[:owner_index] + self.team[owner_index + 1 :]
        turn = slot // self.n
        return others[turn % len(others)]

    def neediest_target(self, slot: int, need: NDArray[np.float64]) -> int:
        """Id of the team mate with the largest ``need`` that the owner of ``slot`` ranges.

        Parameters
        ----------
        slot : int
        need : ndarray of shape (n,)
            How much each robot's link with the owner needs a ranging exchange, in team order
            (the owner's link variances [m^2], ``+inf`` for a link never measured); the owner's
            own entry is ignored.

        Returns
        -------
        int
            The mate with the largest need; of equal ones, the first in round-robin order from
            :meth:`ranging_target` on, so that equal needs (a robot that has measured nothing)
            give the round-robin target.
        """
        n = self.n
        owner_index = slot % n
        start = self.team.index(self.ranging_target(slot))
        best, best_need = start, -np.inf
        for step in range(n):
            k = (start + step) % n
            if k != owner_index and need[k] > best_need:
                best, best_need = k, need[k]
        return self.team[best]
