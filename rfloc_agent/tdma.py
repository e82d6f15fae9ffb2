"""TDMA schedule (docs/design.md §2; paper section 4.2).

Slot ``k`` lasts ``slot_s`` (50 ms) and belongs to the robot at position ``k mod n`` of the team
list (ids sorted ascending). In its own slot a robot ranges one team mate, round robin over the
others in ascending id order, the next one each time its slot comes, and then broadcasts its row.
"""

from __future__ import annotations

from dataclasses import dataclass

SLOT_S = 0.05
"""Default TDMA slot length [s]."""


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
