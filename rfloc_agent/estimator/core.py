"""The agent core: one robot's whole estimator as a sans-I/O state machine.

Inputs are the events of a TDMA slot; outputs are the row to broadcast and the slot's estimate.
Nothing here reads a clock, touches the network or logs. The in-process simulator and the Zenoh
runtime drive the same object::

    core = AgentCore(robot_id=1, team=(1, 2, 3, 4, 5), config=AgentConfig(), seed=7)
    for slot in ...:
        core.start_slot(slot, t)                       # predict every ranging EKF to t
        if core.owns(slot):
            core.on_range(dst, tof_m, rssi_dbm)        # own ranging exchange (if not lost)
            row = core.own_row()                       # broadcast this
        else:
            core.on_row(row_from_owner, rssi_dbm)      # a received broadcast (if not lost)
        estimate = core.finish_slot()                  # positions + covariances, or None

Per slot (docs/design.md §4): rows (Eq. 1-2) -> link matrices -> process variance -> the connected
sub-team -> tracker prediction -> measurement -> tracker step. The profile
(:mod:`rfloc_agent.estimator.profiles`, chosen once from ``config.profile``) supplies the link
matrices,
the process variance, the measurement and the tracker step: for ``paper``, Eq. 3-4, Eq. 13-15,
classical MDS (Eq. 5) with Eq. 6-9 and the Monte-Carlo covariance (Eq. 16-17), and the Kalman
update (Eq. 10-12).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.profiles import AgentConfig, Profile, profile_class
from rfloc_agent.estimator.ranging import LinkFilters
from rfloc_agent.estimator.rows import select_connected_kernel
from rfloc_agent.estimator.tracker import PositionTracker
from rfloc_agent.wire.messages import Estimate, Row
from rfloc_agent.wire.tdma import SLOT_S, Schedule, resolve_schedule


class AgentCore:
    """One robot's estimator: ranging EKFs, row table, MDS, alignment and tracker.

    Parameters
    ----------
    robot_id : int
        This robot's id; must be in ``team``.
    team : sequence of int
        Ids of every robot of the team (sorted internally).
    config : AgentConfig
        Estimator configuration.
    seed : int
        Seed of the keyed Monte-Carlo draws, keyed by ``(seed, robot_id, slot)``.
    slot_s : float
        TDMA slot length [s].

    Attributes
    ----------
    profile : Profile
        The estimator profile's steps (:mod:`rfloc_agent.estimator.profiles`).
    """

    def __init__(
        self,
        robot_id: int,
        team: tuple[int, ...] | list[int],
        config: AgentConfig | None = None,
        seed: int = 0,
        slot_s: float = SLOT_S,
    ) -> None:
        self.schedule = Schedule(tuple(team), slot_s)
        self.team = self.schedule.team
        if robot_id not in self.team:
            raise ValueError(f"robot {robot_id} is not in the team {self.team}")
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.robot_id = int(robot_id)
        self.config = config or AgentConfig()
        self.seed = int(seed)
        self.n = len(self.team)
        self.index = {rid: k for k, rid in enumerate(self.team)}
        self.self_index = self.index[self.robot_id]
        self._mates = [rid for rid in self.team if rid != self.robot_id]
        self._link_of = {rid: k for k, rid in enumerate(self._mates)}
        # each link's ToF bias: the radio's, plus both ends' calibrated offsets
        offsets = dict(self.config.range_offsets_m)
        robot_offsets = np.array([offsets.get(r, 0.0) for r in self.team])
        self._bias_m = self.config.ranging.tof_bias_m + robot_offsets[:, None] + robot_offsets
        """Every link's ToF bias [m] (n, n): what the filters and the exchanges in rows
        remove."""
        own = self._bias_m[self.self_index, [self.index[r] for r in self._mates]]
        self.links = LinkFilters(self.n - 1, self.config.ranging, own)
        self.slot_s = float(slot_s)
        self._exchange: tuple[int, float] | None = None
        """This slot's own exchange, ``(dst, tof_m)``, for its row."""
        self.ranging_schedule = resolve_schedule(self.config.ranging_schedule, self.n)
        """``round-robin`` or ``neediest``: the configured schedule for this team's size."""
        # Row table (Eq. 1-2): row i is what robot i last broadcast, with its slot.
        self.D = np.zeros((self.n, self.n))
        self.V = np.full((self.n, self.n), np.inf)
        np.fill_diagonal(self.V, 0.0)
        self.row_slot = np.full(self.n, -1, dtype=np.int64)
        self.tracker = PositionTracker(self.n, self.self_index)
        self._process_var = np.zeros((self.n, 2))
        self.profile: Profile = profile_class(self.config.profile)(
            self.config, self.robot_id, self.seed, self.n, self.self_index, float(slot_s)
        )

        # Work buffers of finish_slot, overwritten every slot.
        self._G = np.zeros((self.n, self.n))
        self._W = np.zeros((self.n, self.n))
        self._selected = np.zeros(self.n, dtype=bool)
        self._id_cache: dict[bytes, tuple[NDArray[np.intp], tuple[int, ...]]] = {}
        self.slot: int | None = None
        self.t = 0.0
        self._finished = True

    @property
    def mates(self) -> tuple[int, ...]:
        """The team mates' ids, in the order of :attr:`links` (one ranging filter each)."""
        return tuple(self._mates)

    # ----------------------------------------------------------------------------- slot events
    def owns(self, slot: int) -> bool:
        """Whether this robot transmits in ``slot``."""
        return self.schedule.owner(slot) == self.robot_id

    def ranging_target(self, slot: int) -> int | None:
        """The robot this one ranges in ``slot``, or None if the slot is not its own.

        By :attr:`ranging_schedule`: round robin, or the mate whose link had the largest
        variance ``W`` in the last finished slot (before the first one, every link is equally
        unknown: the round-robin target). The choice depends on the robot's state, so the
        session and the simulator ask at the same point of the run (``docs/design.md`` §2).
        """
        if not self.owns(slot):
            return None
        if self.ranging_schedule == "round-robin":
            return self.schedule.ranging_target(slot)
        return self.schedule.neediest_target(slot, self._W[self.self_index])

    def start_slot(self, slot: int, t: float) -> None:
        """Begin slot ``slot`` at virtual time ``t`` [s]: predict every ranging EKF to ``t``."""
        if self.slot is not None and slot <= self.slot:
            raise ValueError(f"slots must increase: got {slot} after {self.slot}")
        self.slot = int(slot)
        self.t = float(t)
        self._finished = False
        self._exchange = None
        self.links.predict(self.t)

    def on_range(self, dst: int, tof_m: float, rssi_dbm: float | None) -> None:
        """Apply this slot's own ranging exchange with ``dst``: ToF [m], then RSSI [dBm] (None:
        the radio measures none, and the link runs on ToF alone)."""
        link = self._link_of.get(int(dst))
        if link is None:
            raise ValueError(f"robot {dst} is not a team mate of robot {self.robot_id}")
        self.links.update_tof(link, float(tof_m))
        if rssi_dbm is not None:
            self.links.update_rssi(link, float(rssi_dbm))
        self._exchange = (int(dst), float(tof_m))
        i, j = self.self_index, self.index[int(dst)]
        # stamped at the slot's time, as the mates stamp it from the row
        t_slot = self._current_slot() * self.slot_s
        self.profile.exchange(t_slot, i, j, float(tof_m) - self._bias_m[i, j])

    def on_row(self, row: Row, rssi_dbm: float | None) -> None:
        """A received broadcast: store the sender's row and apply the frame's RSSI [dBm] (None:
        none measured).

        Entries for ids outside the team are ignored; team ids missing from the row count as
        never measured.
        """
        i = self.index.get(row.src)
        if i is None or row.src == self.robot_id:
            return
        if row.slot <= self.row_slot[i]:
            return  # an old or repeated frame never replaces a newer one
        if row.ids == self.team:
            self.D[i] = row.d_m
            self.V[i] = row.var_m2
        else:
            self.D[i] = 0.0
            self.V[i] = np.inf
            for rid, dist, v in zip(row.ids, row.d_m, row.var_m2, strict=True):
                j = self.index.get(rid)
                if j is not None:
                    self.D[i, j], self.V[i, j] = dist, v
        self.D[i, i] = self.V[i, i] = 0.0
        self.row_slot[i] = row.slot
        if row.exchange is not None:  # the sender's exchange of the slot: every link's data
            dst, tof_m = row.exchange
            j = self.index.get(dst)
            if j is not None and j != i:
                self.profile.exchange(row.slot * self.slot_s, i, j, tof_m - self._bias_m[i, j])
        if rssi_dbm is not None:
            self.links.update_rssi(self._link_of[row.src], float(rssi_dbm))

    def own_row(self) -> Row:
        """This robot's current row of ``D`` and ``V``, to broadcast in its slot."""
        self._refresh_own_row()
        i = self.self_index
        return Row(
            self.robot_id,
            self._current_slot(),
            self.team,
            self.D[i],
            self.V[i],
            exchange=self._exchange,
        )

    def finish_slot(self, measure: bool = True) -> Estimate | None:
        """Estimate the team's positions from the slot's data (docs/design.md §4).

        Parameters
        ----------
        measure : bool
            False: only predict the tracker, as in a slot without a measurement, and skip the
            MDS (the dear part of the slot); the ranging filters and rows have taken the
            slot's data all the same. An agent behind real time does so (§2).

        Returns
        -------
        Estimate or None
            None while fewer than ``config.min_robots`` robots are connected by known links and
            no earlier estimate exists; otherwise the tracker's estimate (only predicted in
            slots without a measurement).
        """
        slot = self._current_slot()
        if self._finished:
            raise RuntimeError(f"slot {slot} is already finished")
        self._finished = True
        self._refresh_own_row()
        G, W, selected = self._G, self._W, self._selected
        tracker, profile = self.tracker, self.profile
        profile.link_matrices(self.D, self.V, self.row_slot, slot, self.links, G, W)
        profile.process_variance(tracker, W, self._process_var)
        select_connected_kernel(W, self.self_index, selected)
        count = int(np.count_nonzero(selected))
        tracker.predict(self._process_var)
        if measure and count >= self.config.min_robots:
            measured, Q = self._measure(G, W, selected, count, slot)
            profile.track(tracker, measured, Q, selected)
            measured_ids = self.team if count == self.n else self._ids_of(selected)[1]
        elif not tracker.initialised:
            return None
        else:
            measured_ids = ()
        known, ids = self._ids_of(tracker.known)
        if len(ids) == self.n:  # Estimate keeps its own read-only copies
            pos, cov, link_var = tracker.positions, tracker.covariances(), W
        else:
            pos, cov = tracker.positions[known], tracker.covariances()[known]
            link_var = W[np.ix_(known, known)]
        return Estimate(
            src=self.robot_id,
            slot=slot,
            t=self.t,
            ids=ids,
            pos_m=pos,
            cov_m2=cov,
            profile=self.config.profile,
            measured=measured_ids,
            link_var_m2=link_var,
        )

    # ------------------------------------------------------------------------------- internals
    def _ids_of(self, mask: NDArray[np.bool_]) -> tuple[NDArray[np.intp], tuple[int, ...]]:
        """Indices and ids of the robots in ``mask`` (cached: masks repeat slot after slot)."""
        key = mask.tobytes()
        found = self._id_cache.get(key)
        if found is None:
            idx = np.flatnonzero(mask)
            found = (idx, tuple(self.team[k] for k in idx))
            self._id_cache[key] = found
        return found

    def _current_slot(self) -> int:
        if self.slot is None:
            raise RuntimeError("no slot started yet: call start_slot first")
        return self.slot

    def _refresh_own_row(self) -> None:
        i = self.self_index
        # Link k is team mate k, i.e. the team without self.
        self.links.write_row(self.D[i], self.V[i], i)
        self.row_slot[i] = self._current_slot()

    def _measure(
        self,
        G: NDArray[np.float64],
        W: NDArray[np.float64],
        selected: NDArray[np.bool_],
        count: int,
        slot: int,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Aligned positions of the selected robots (n, 2) and their covariance (2m', 2m'),
        ``m'`` the selected robots other than self, by the profile's method: the connected
        sub-team is cut out for :meth:`Profile.measure` and its result scattered back."""
        tracker = self.tracker
        voters = tracker.known.copy()
        if count == self.n:  # the usual case: the whole team
            idx = None
            self_sub = self.self_index
            G_s, W_s, reference = G, W, tracker.positions
        else:  # the connected sub-team, in team order
            idx = self._ids_of(selected)[0]
            self_sub = int(np.searchsorted(idx, self.self_index))
            G_s, W_s = G[np.ix_(idx, idx)], W[np.ix_(idx, idx)]
            reference, voters = tracker.positions[idx], voters[idx]
        voters[self_sub] = False
        measured, Q = self.profile.measure(G_s, W_s, reference, voters, self_sub, slot, idx)
        if idx is None:
            return measured, Q
        full = np.zeros((self.n, 2))
        full[idx] = measured
        return full, Q


def warm_up(config: AgentConfig | None = None) -> None:
    """Run every compiled kernel of ``config``'s profile once on a made-up 3-robot team.

    The first call of each numba kernel in a process loads it from the on-disk cache (or
    compiles it), which takes a few hundred milliseconds; a process that must meet a 50 ms slot
    calls this before it goes live.
    """
    core = AgentCore(1, (1, 2, 3), config, seed=0)
    bias = core.config.ranging.tof_bias_m
    for slot in range(3):
        core.start_slot(slot, SLOT_S * slot)
        core.on_range(2 + slot % 2, 3.0 + bias, -50.0)
        core.on_row(Row(2, slot, (1, 2, 3), [3.0, 0.0, 5.0], [0.4, 0.0, 0.4]), -50.0)
        core.on_row(Row(3, slot, (1, 2, 3), [4.0, 5.0, 0.0], [0.4, 0.4, 0.0]), -50.0)
        core.own_row()
        core.finish_slot()
