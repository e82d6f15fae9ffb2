"""Estimator profiles: the steps of a slot's estimate in which the methods differ.

:class:`rfloc_agent.estimator.core.AgentCore` runs the same pipeline for every profile
(``docs/design.md`` §4): rows -> **link matrices** -> **process variance** -> connected
sub-team -> tracker prediction -> **measurement** -> **tracker step**. A profile supplies the
four steps in bold; it is chosen once, when the core is made, from ``AgentConfig.profile``.

* :class:`PaperProfile` (``paper``): the paper's method exactly: Eq. 3-4, the process noise of
  Eq. 13-15, classical MDS with Eq. 6-9 and the Monte-Carlo covariance of Eq. 16-17, and a Kalman
  update (Eq. 10-12).
* :class:`ImprovedProfile` (``improved``, the default): both directions of a link fused and
  stale rows aged, weighted SMACOF with least-squares alignment, the Fisher-information
  covariance with fold ambiguities, and each slot's measurement taken as the state.
* :class:`UwbProfile` (``uwb``): ``improved`` for a real two-way-ranging radio: each robot's
  range offset learnt online from the team's redundant geometry, and the ranging filters'
  noise scaled to their own innovations (``docs/design.md`` §4.10).

A new profile is one new class here: subclass :class:`Profile`, give it a ``name`` (and, if it
needs them, ``ranging_defaults``) and implement the four steps; defining it registers it, and
every tool's ``--profile`` option offers it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator import keyed_random
from rfloc_agent.estimator.covariance import correlated_link_covariance, rotation_about_self
from rfloc_agent.estimator.measurement import improved_measurement_kernel, paper_measurement_kernel
from rfloc_agent.estimator.offsets import OffsetConfig, RangeOffsets
from rfloc_agent.estimator.ranging import LinkFilters, RangingConfig
from rfloc_agent.estimator.rows import fuse_kernel, symmetrise_kernel
from rfloc_agent.estimator.smacof import DEFAULT_MAX_ITERATIONS, DEFAULT_TOLERANCE
from rfloc_agent.estimator.tracker import (
    PositionTracker,
    motion_variance,
    paper_process_variance_kernel,
)
from rfloc_agent.estimator.window import TrajectoryWindow, WindowConfig
from rfloc_agent.wire.tdma import RANGING_SCHEDULES

_REGISTRY: dict[str, type[Profile]] = {}


class Profile:
    """The profile-specific steps of one robot's estimator.

    Parameters
    ----------
    config : AgentConfig
    robot_id : int
    seed : int
        Seed of the robot's keyed draws.
    n : int
        Team size.
    self_index : int
        The robot's index in the (sorted) team.
    slot_s : float
        TDMA slot [s].
    """

    name: ClassVar[str]
    """The profile's name on the command line, in configs and on the wire."""
    ranging_defaults: ClassVar[Mapping[str, Any]] = {}
    """:class:`rfloc_agent.estimator.ranging.RangingConfig` fields that differ from its defaults."""
    ranging_schedule: ClassVar[str] = "round-robin"
    """The default :attr:`AgentConfig.ranging_schedule`."""
    learns_offsets: ClassVar[bool] = False
    """The default :attr:`AgentConfig.online_offsets`."""
    offset_defaults: ClassVar[Mapping[str, Any]] = {}
    """:class:`rfloc_agent.estimator.offsets.OffsetConfig` fields that differ from its
    defaults, for :attr:`AgentConfig.offsets`."""
    fits_window: ClassVar[bool] = False
    """The default :attr:`AgentConfig.positions_window`."""
    window_defaults: ClassVar[Mapping[str, Any]] = {}
    """:class:`rfloc_agent.estimator.window.WindowConfig` fields that differ from its defaults,
    for :attr:`AgentConfig.window`."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.name in _REGISTRY:
            raise TypeError(f"a profile named {cls.name!r} exists already")
        _REGISTRY[cls.name] = cls

    def __init__(
        self,
        config: AgentConfig,
        robot_id: int,
        seed: int,
        n: int,
        self_index: int,
        slot_s: float,
    ) -> None:
        self.config = config
        self.robot_id = robot_id
        self.seed = seed
        self.n = n
        self.self_index = self_index
        self.slot_s = slot_s

    def link_matrices(
        self,
        D: NDArray[np.float64],
        V: NDArray[np.float64],
        row_slot: NDArray[np.int64],
        slot: int,
        links: LinkFilters,
        G: NDArray[np.float64],
        W: NDArray[np.float64],
    ) -> None:
        """Write the symmetric distances ``G`` and variances ``W`` (n, n) of the slot.

        Parameters
        ----------
        D, V : ndarray of shape (n, n)
            The team's rows of distances [m] and variances [m^2] (Eq. 1-2).
        row_slot : ndarray of shape (n,), int
            Slot in which each row was sent (-1: never received).
        slot : int
            The slot being finished.
        links : LinkFilters
            The robot's own ranging filters.
        G, W : ndarray of shape (n, n)
            Outputs [m], [m^2]; ``W = +inf`` for an unknown link.
        """
        raise NotImplementedError

    def exchange(self, t_s: float, a: int, b: int, range_m: float) -> None:
        """A ranging exchange of robots ``a`` and ``b`` (team indices) at ``t_s`` [s], its ToF
        bias removed [m]: the robot's own, or one that a row carried. Ignored by default."""

    def process_variance(
        self, tracker: PositionTracker, W: NDArray[np.float64], out: NDArray[np.float64]
    ) -> None:
        """Write the per-robot random-walk variance (n, 2) [m^2] of the tracker's prediction,
        after :meth:`link_matrices` of the same slot."""
        raise NotImplementedError

    def measure(
        self,
        G: NDArray[np.float64],
        W: NDArray[np.float64],
        reference: NDArray[np.float64],
        voters: NDArray[np.bool_],
        self_index: int,
        slot: int,
        members: NDArray[np.intp] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The aligned positions of a connected sub-team and their covariance.

        Parameters
        ----------
        G, W : ndarray of shape (m, m)
            The sub-team's link matrices, every link known.
        reference : ndarray of shape (m, 2)
            The tracker's previous positions, self at the origin [m].
        voters : ndarray of shape (m,), bool
            Robots whose reference is valid (self excluded).
        self_index : int
            Self's row in the sub-team.
        slot : int
        members : ndarray of int, optional
            The sub-team's indices in the team, ascending; None: the whole team.

        Returns
        -------
        measured : ndarray of shape (m, 2)
            Positions [m], self at the origin.
        Q : ndarray of shape (2 (m - 1), 2 (m - 1))
            Covariance of the stacked positions of the robots other than self [m^2].
        """
        raise NotImplementedError

    def track(
        self,
        tracker: PositionTracker,
        measured: NDArray[np.float64],
        Q: NDArray[np.float64],
        selected: NDArray[np.bool_],
    ) -> None:
        """Bring the measurement of the robots in ``selected`` (n,) into the tracker
        (:meth:`PositionTracker.update` for its arguments)."""
        raise NotImplementedError


class PaperProfile(Profile):
    """The paper's method (Eq. 3-17), the reproduction target."""

    name = "paper"

    def link_matrices(self, D, V, row_slot, slot, links, G, W) -> None:
        # Eq. 3-4: each link takes the direction measured with the smaller variance
        symmetrise_kernel(D, V, G, W)

    def process_variance(self, tracker, W, out) -> None:
        # Eq. 13-15
        paper_process_variance_kernel(tracker.positions, tracker.known, W, self.n, out)

    def measure(self, G, W, reference, voters, self_index, slot, members=None):
        # Eq. 5-9 and the q Monte-Carlo runs of Eq. 16-17, keyed by (seed, robot, slot)
        m = G.shape[0]
        q = self.config.mc_draws
        a = keyed_random.normals(
            (self.seed, self.robot_id, slot, keyed_random.DrawKind.MONTE_CARLO),
            q * m * (m - 1) // 2,
        ).reshape(q, -1)
        return paper_measurement_kernel(G, W, a, reference, voters, self_index)

    def track(self, tracker, measured, Q, selected) -> None:
        # Eq. 10-12
        tracker.update(measured, Q, selected)


class ImprovedProfile(Profile):
    """Ours, chosen by measurement (``docs/design.md`` §4 and §10)."""

    name = "improved"
    ranging_defaults: ClassVar[Mapping[str, Any]] = {
        "rssi_censor_margin_db": 4.5,
        "rssi_var_dbm2": 160.0,
        "rate_time_constant_s": 16.0,
    }
    """Skip RSSI readings predicted within one noise standard deviation (4.5 dB) of
    saturation: removes the heavy error tail of close robots
    (:attr:`rfloc_agent.estimator.ranging.RangingConfig.rssi_censor_margin_db`). And weigh each RSSI
    reading as if its variance were 160 dB^2, eight times the channel's 20: with the channel's
    own variance the link filters, between two ToFs, trust RSSI far more than its errors
    allow (the joint estimate of distance and path-loss parameters from RSSI alone is not
    the linear problem the EKF assumes), which is what made teams of 15 and 20 robots
    over-confident (``docs/design.md`` §10). And let each link's distance rate revert to zero
    with a 16-s time constant (Singer's model) instead of keeping it forever: over the long
    gaps between a large team's ToFs a link's variance then grows more slowly than with
    constant velocity. 16 s is a measured compromise, not the motion's own time constant
    (about 3 s, with which the links alone are calibrated but the positions over-confident:
    the links of one robot err together as it moves, ``docs/design.md`` §10)."""
    ranging_schedule: ClassVar[str] = "auto"
    """Round robin in teams of fewer than 10 robots, the neediest link from 10 on
    (:data:`rfloc_agent.wire.tdma.AUTO_NEEDIEST_FROM`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._speed_m_s = 0.0
        self._age_var = np.zeros(self.n)
        self._unmeasured = np.zeros(self.n, dtype=np.int64)
        """Slots since each robot last entered a measurement."""
        c = self.config
        self.offsets = RangeOffsets(self.n, c.offsets, self.slot_s) if c.online_offsets else None
        """The team's range offsets, learned online (``docs/design.md`` §4.10), or None."""
        self._exchange_var_m2 = c.ranging.tof_var_m2
        fits = c.positions_window and self.n >= c.window.min_robots
        self.window = self._make_window() if fits else None
        """The windowed positions stage (``docs/design.md`` §4.11), or None."""
        self._relative = self._relative_to_self() if fits else None
        """``T`` (2 (n - 1), 2 n): the window's stacked positions to ``x_j - x_self``."""

    def _make_window(self) -> TrajectoryWindow:
        c = self.config
        step = c.window.step_s or self.n * self.slot_s
        own, common = c.offsets.prior_var_m2, c.offsets.prior_common_var_m2
        capacity = math.ceil((c.window.window_s + 2 * step) / self.slot_s) + 2
        return TrajectoryWindow(
            self.n,
            c.window,
            step,
            np.eye(self.n) * own + common,
            max(c.offsets.excess_prior_m2, 1e-6),
            capacity,
        )

    def exchange(self, t_s: float, a: int, b: int, range_m: float) -> None:
        if self.window is not None:
            self.window.add(t_s, a, b, range_m)

    def link_matrices(self, D, V, row_slot, slot, links, G, W) -> None:
        # both directions fused by inverse variance, a row of age a grown by (v a)^2
        self._speed_m_s = self._stale_speed(links)
        np.multiply(slot - row_slot, self._speed_m_s * self.slot_s, out=self._age_var)
        np.square(self._age_var, out=self._age_var)
        fuse_kernel(D, V, self._age_var, G, W)
        # what one exchange weighs: the ToF variance the filters use
        self._exchange_var_m2 = links.config.tof_var_m2 * links.noise_scale
        if self.offsets is not None:
            self.offsets.correct(G, W)

    def process_variance(self, tracker, W, out) -> None:
        # robots not measured for a slots have moved up to a v slot_s since
        self._unmeasured += 1
        motion_variance(self._unmeasured, self._speed_m_s * self.slot_s, out)

    def measure(self, G, W, reference, voters, self_index, slot, members=None):
        window, t = self.window, slot * self.slot_s
        if window is not None and members is None and window.initialised:
            fitted = None
            if not window.stale(t):  # after a gap, start again from the shape
                fitted = self._window_measure(t, self_index)
            if fitted is not None:
                # the offsets keep learning for the slots that fall back to the shape
                self._teach_offsets(G, W, *fitted, self_index, t)
                return fitted
            window.restart()
        measured, Q = self._shape_measure(G, W, reference, voters, self_index, slot, members)
        if (
            window is not None
            and members is None
            and window.held(t - window.config.window_s) >= window.L
        ):
            # the slot's shape starts the window once it holds a link's worth of exchanges
            # (docs/design.md §4.11)
            prior_var = self.config.prior_sd_fraction**2 * float(np.mean(G**2))
            window.initialise(t, measured, prior_var)
        return measured, Q

    def _window_measure(
        self, t: float, self_index: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The windowed stage's positions at ``t`` [s], self at the origin, and their
        covariance with the rotation about self projected out (the gauge of
        :func:`rfloc_agent.estimator.covariance.fisher_covariance`); None when the solve
        failed (a singular system, numbers that are not finite)."""
        assert self.window is not None
        sd = self.config.window.exchange_sd_m
        try:
            X, C = self.window.solve(t, self._exchange_var_m2 if sd is None else sd * sd)
        except np.linalg.LinAlgError:
            return None
        if not (np.isfinite(X).all() and np.isfinite(C).all()):
            return None
        if self.window.misfit > self.config.window.misfit_max:
            return None  # folded: start again from the slot's shape
        measured = X - X[self_index]
        r = rotation_about_self(measured, self_index)
        Pr = np.eye(r.size) - np.outer(r, r)
        T = self._relative
        assert T is not None
        return measured, Pr @ T @ C @ T.T @ Pr

    def _relative_to_self(self) -> NDArray[np.float64]:
        """``T`` (2 (n - 1), 2 n): stacked positions to ``x_j - x_self`` for every ``j`` but
        self."""
        n, i = self.n, self.self_index
        T = np.zeros((2 * (n - 1), 2 * n))
        for e, j in enumerate(np.flatnonzero(np.arange(n) != i)):
            T[2 * e : 2 * e + 2, 2 * j : 2 * j + 2] = np.eye(2)
            T[2 * e : 2 * e + 2, 2 * i : 2 * i + 2] = -np.eye(2)
        return T

    def _teach_offsets(self, G, W, measured, Q, self_index: int, t: float) -> None:
        """An update of the online offsets from the whole team's links, when one is due
        (``docs/design.md`` §4.10): ``Q`` (the positions' covariance but self's) spread to
        the team's ``2 n`` coordinates, for the links' errors across them."""
        offsets = self.offsets
        if offsets is None or G.shape[0] != self.n or not offsets.due(t):
            return
        cov = np.zeros((2 * self.n, 2 * self.n))
        others = np.ones(2 * self.n, dtype=bool)
        others[2 * self_index : 2 * self_index + 2] = False
        cov[np.ix_(others, others)] = Q
        offsets.update(G, W, measured, t, self._exchange_var_m2, cov)

    def _shape_measure(self, G, W, reference, voters, self_index, slot, members):
        """The slot's own shape: weighted SMACOF, the Fisher covariance with folds, and what
        the offsets' error shares between links (``docs/design.md`` §4.7, §4.10)."""
        c = self.config
        measured, Q, _ = improved_measurement_kernel(
            G,
            W,
            reference,
            voters,
            self_index,
            c.smacof_max_iterations,
            c.smacof_tolerance,
            c.prior_sd_fraction,
            c.fold_prior,
        )
        t = slot * self.slot_s
        if self.offsets is None:
            return measured, Q
        # what is left of the offsets, shared by every link of a robot, widens the positions'
        # covariance (docs/design.md §4.10)
        links, S = self.offsets.shared_link_errors(members)
        prior_var = c.prior_sd_fraction**2 * float(np.mean(G[links] ** 2))
        shared = correlated_link_covariance(measured, W, self_index, prior_var, links, S)
        # the links' residuals teach the offsets; the links' own errors across them lengthen
        # the fitted distances (the offsets' errors are along them)
        self._teach_offsets(G, W, measured, Q, self_index, t)
        return measured, Q + shared

    def track(self, tracker, measured, Q, selected) -> None:
        # successive measurements share their ranging errors: the measurement is the state
        tracker.reset(measured, Q, selected)
        self._unmeasured[selected] = 0

    def _stale_speed(self, links: LinkFilters) -> float:
        """Relative speed [m/s] by which old rows and unmeasured robots age: the configured
        one, or the RMS radial rate of this robot's links with its uncertainty, the latter
        counted up to ``stale_rate_var_cap_m2_s2`` (the team moves as fast as its links
        change).

        Between two ToFs a link's rate variance climbs towards the link model's stationary
        ``q tau / 2`` (4 m^2/s^2 in ``improved``, a bound the filter keeps for safety, against
        the generated paths' 0.29): counted whole, it aged every row as if the robots moved at
        1-2 m/s, and the ellipses were too wide for most estimates (15 robots: 47 % inside
        1 sigma, median NEES 1.08 against 1.39); not counted at all, too narrow at 20 robots
        (``docs/design.md`` §10).
        """
        c = self.config
        if c.stale_speed_m_s is not None:
            return c.stale_speed_m_s
        ok = links.initialised
        if not ok.any():
            return c.stale_speed_floor_m_s
        rate2 = links.x[ok, 1] ** 2 + np.minimum(links.P[ok, 1, 1], c.stale_rate_var_cap_m2_s2)
        return max(math.sqrt(float(rate2.mean())), c.stale_speed_floor_m_s)


class UwbProfile(ImprovedProfile):
    """``improved`` for a real two-way-ranging radio (``docs/design.md`` §4.10 and §10).

    Measured on the TIERS UWB data (``tiers4``), a real radio's ranges read long by an offset
    per robot (+0.07 to +0.6 m) and spread far less than the emulated radio's (0.09 m against
    0.63 m): the profile learns every robot's offset online from the residuals of the team's
    fitted shape (:mod:`rfloc_agent.estimator.offsets`), and scales the ranging filters'
    noise to their own ToF innovations (:attr:`RangingConfig.noise_scale_window`). On the
    emulated radio, whose ranges have no offsets, learning them costs accuracy
    (``docs/design.md`` §10), so ``improved`` does not.
    """

    name = "uwb"
    ranging_defaults: ClassVar[Mapping[str, Any]] = {
        **ImprovedProfile.ranging_defaults,
        "noise_scale_window": 60,
        "noise_scale_bounds": (0.025, 10.0),
    }
    """Fit the filters' noise to their last 60 ToF innovations, down to a fortieth of the
    configured (the ToF variance then no less than 0.01 m^2: a real radio's error constant
    on a link, which innovations cannot show, is about 0.1 m after the offsets)."""
    learns_offsets: ClassVar[bool] = True
    offset_defaults: ClassVar[Mapping[str, Any]] = {
        "excess_time_s": 10.0,
        "prior_var_m2": 0.04,
        "prior_common_var_m2": 0.05,
        "excess_prior_m2": 0.02,
        "excess_prior_dof": 100.0,
    }
    """Add the links' excess variance that the shape's residuals show, over 10 s. The priors of
    a two-way-ranging UWB radio, for what a team cannot tell (``docs/design.md`` §4.10):
    each robot's offset 0.2 m of its own and 0.22 m common to the team, the links' persistent
    error 0.14 m worth 100 residual degrees of freedom (against about 30 in a 7-robot team's
    10 s of residuals, which forget and the prior does not: a static team's residuals show
    only part of its links' errors); chosen on the tuning half of the held-out variants
    (``benchmarks/bench_real_ranges.py --variants``)."""
    fits_window: ClassVar[bool] = True
    window_defaults: ClassVar[Mapping[str, Any]] = {"exchange_sd_m": 0.25}
    """Fit the window to every exchange of the team (``docs/design.md`` §4.11), each weighed as
    if its error were 0.25 m: a real radio's errors persist from one exchange of a link to the
    next beyond the links' constant part, and weighed by the white noise alone (0.05-0.1 m)
    the trajectory follows them; chosen on the tuning half of the held-out variants (§10)."""


PROFILES: tuple[str, ...] = tuple(_REGISTRY)
"""Names of the estimator profiles: ``paper`` is the paper's method exactly, ``improved`` ours,
``uwb`` ours for a real ranging radio."""

DEFAULT_PROFILE = ImprovedProfile.name
"""The profile used when none is named."""

MEASURED_RANGES_PROFILE = UwbProfile.name
"""The profile that ``rfloc sim``, ``rfloc emulator`` and ``rfloc launch`` use when none is
named and the run plays a real radio's recorded ranges (``--ranges``, ``tiers4``): ``uwb``
learns what a real radio gets wrong, which the emulated radio does not (``docs/design.md``
§10)."""


def profile_class(name: str) -> type[Profile]:
    """The profile named ``name``; raises ValueError naming the known ones."""
    found = _REGISTRY.get(name)
    if found is None:
        raise ValueError(f"unknown profile {name!r}; expected one of {PROFILES}")
    return found


def profile_ranging(profile: str, **overrides: Any) -> RangingConfig:
    """The ranging defaults of ``profile`` (its ``ranging_defaults``) with ``overrides``."""
    return RangingConfig(**{**profile_class(profile).ranging_defaults, **overrides})


@dataclass(frozen=True)
class AgentConfig:
    """Configuration of one agent's estimator.

    Parameters
    ----------
    profile : str
        Estimator profile, one of :data:`rfloc_agent.estimator.profiles.PROFILES`.
    mc_draws : int
        Number ``q`` of Monte-Carlo MDS runs for the measurement covariance (Eq. 16-17).
    min_robots : int
        Fewest robots (self included) an estimate is made for.
    ranging : RangingConfig, optional
        Per-link EKF tuning; default :func:`profile_ranging` of ``profile``.
    ranging_schedule : str, optional
        Whom the robot ranges in its slot, one of :data:`rfloc_agent.wire.tdma.RANGING_SCHEDULES`;
        default the profile's (``paper``: ``round-robin``; ``improved``: ``auto``, round robin
        in teams of fewer than 10 robots and ``neediest`` from 10 on, ``docs/design.md`` §10).
    stale_speed_m_s : float or None
        ``improved``: RMS relative speed of two robots [m/s]; a row received ``a`` seconds
        ago has its variances grown by ``(speed a)^2``, and a robot not measured for ``a``
        seconds its position variance by the same. None: estimated every slot from the
        robot's own links, ``sqrt(mean(d_dot^2 + min(var(d_dot), stale_rate_var_cap_m2_s2)))``,
        at least ``stale_speed_floor_m_s``.
    stale_rate_var_cap_m2_s2 : float
        Most of a link's rate variance that the estimated speed counts [m^2/s^2]: beyond it,
        the variance is the link model's bound for a link long without ToF, not the team's
        speed (``docs/design.md`` §10).
    stale_speed_floor_m_s : float
        Least estimated relative speed [m/s].
    smacof_max_iterations, smacof_tolerance : int, float
        ``improved``: weighted-SMACOF stopping rule.
    prior_sd_fraction : float
        ``improved``: standard deviation of the weak prior on each position that gives
        directions the links do not see (collinear or coincident robots) a finite variance, as
        a fraction of the RMS distance of the slot's links: a formation's own size sets how far
        off such a direction can be (a fixed prior in metres is too tight for a large team and
        too loose for a small one).
    fold_prior : float
        ``improved``: prior weight of a folded alternative solution (a robot reflected across
        the line through two others) against the chosen one; its likelihood ratio
        ``exp(-stress excess / 2)`` multiplies it. Chosen by measurement (README).
    online_offsets : bool, optional
        ``improved`` and ``uwb``: learn each robot's range offset online from the team's
        redundant geometry (:mod:`rfloc_agent.estimator.offsets`, ``docs/design.md`` §4.10);
        default the profile's (``uwb`` only).
    offsets : OffsetConfig, optional
        Their tuning; default the profile's (``offset_defaults``).
    positions_window : bool, optional
        ``improved`` and ``uwb``: fit the team's trajectory over the last seconds to every
        exchange the robot holds, its own and those its mates' rows carry, instead of each
        slot's shape alone (:mod:`rfloc_agent.estimator.window`, ``docs/design.md`` §4.11);
        default the profile's (``uwb`` only). Its offsets' and links' priors are
        ``offsets``'s (``prior_var_m2``, ``prior_common_var_m2``, ``excess_prior_m2``).
    window : WindowConfig, optional
        Its tuning; default the profile's (``window_defaults``).
    range_offsets_m : tuple of (int, float)
        Calibrated ``(robot, offset [m])`` pairs (``rfloc calibrate``,
        :mod:`rfloc_agent.calibration`): link ``i -> j``'s ToF bias is
        ``ranging.tof_bias_m + o_i + o_j``; a robot not named has offset 0.
    """

    profile: str = DEFAULT_PROFILE
    mc_draws: int = 10
    min_robots: int = 3
    ranging: RangingConfig = None  # type: ignore[assignment]  # set in __post_init__
    ranging_schedule: str = None  # type: ignore[assignment]  # set in __post_init__
    stale_speed_m_s: float | None = None
    stale_speed_floor_m_s: float = 0.05
    stale_rate_var_cap_m2_s2: float = 1.0
    smacof_max_iterations: int = DEFAULT_MAX_ITERATIONS
    smacof_tolerance: float = DEFAULT_TOLERANCE
    prior_sd_fraction: float = 0.5
    fold_prior: float = 0.1
    online_offsets: bool = None  # type: ignore[assignment]  # set in __post_init__
    offsets: OffsetConfig = None  # type: ignore[assignment]  # set in __post_init__
    positions_window: bool = None  # type: ignore[assignment]  # set in __post_init__
    window: WindowConfig = None  # type: ignore[assignment]  # set in __post_init__
    range_offsets_m: tuple[tuple[int, float], ...] = ()

    def __post_init__(self) -> None:
        profile_class(self.profile)  # raises for an unknown name
        if self.ranging is None:
            object.__setattr__(self, "ranging", profile_ranging(self.profile))
        if self.ranging_schedule is None:
            schedule = profile_class(self.profile).ranging_schedule
            object.__setattr__(self, "ranging_schedule", schedule)
        if self.ranging_schedule not in RANGING_SCHEDULES:
            raise ValueError(
                f"ranging_schedule must be one of {', '.join(RANGING_SCHEDULES)}, "
                f"got {self.ranging_schedule!r}"
            )
        if self.mc_draws < 2:
            raise ValueError(f"mc_draws must be >= 2 to estimate a covariance, got {self.mc_draws}")
        if self.stale_speed_m_s is not None and not self.stale_speed_m_s >= 0:
            raise ValueError(f"stale_speed_m_s must be >= 0 or None, got {self.stale_speed_m_s}")
        if not self.stale_rate_var_cap_m2_s2 >= 0:
            raise ValueError(
                f"stale_rate_var_cap_m2_s2 must be >= 0, got {self.stale_rate_var_cap_m2_s2}"
            )
        if not self.stale_speed_floor_m_s >= 0:
            raise ValueError(
                f"stale_speed_floor_m_s must be >= 0, got {self.stale_speed_floor_m_s}"
            )
        if not self.prior_sd_fraction > 0:
            raise ValueError(f"prior_sd_fraction must be > 0, got {self.prior_sd_fraction}")
        if self.smacof_max_iterations < 1 or not self.smacof_tolerance >= 0:
            raise ValueError("smacof_max_iterations must be >= 1 and smacof_tolerance >= 0")
        if self.min_robots < 3:
            raise ValueError(f"min_robots must be >= 3 for 2-D positions, got {self.min_robots}")
        if self.online_offsets is None:
            learns = profile_class(self.profile).learns_offsets
            object.__setattr__(self, "online_offsets", learns)
        defaults = profile_class(self.profile).offset_defaults
        if self.offsets is None or isinstance(self.offsets, Mapping):  # a TOML table
            fields = {**defaults, **_table("offsets", OffsetConfig, self.offsets)}
            object.__setattr__(self, "offsets", OffsetConfig(**fields))
        if self.positions_window is None:
            object.__setattr__(self, "positions_window", profile_class(self.profile).fits_window)
        if self.window is None or isinstance(self.window, Mapping):  # a TOML table
            fields = {
                **profile_class(self.profile).window_defaults,
                **_table("window", WindowConfig, self.window),
            }
            object.__setattr__(self, "window", WindowConfig(**fields))
        pairs = tuple((int(r), float(o)) for r, o in self.range_offsets_m)
        if len({r for r, _ in pairs}) != len(pairs):
            raise ValueError(f"range_offsets_m names a robot twice: {pairs}")
        object.__setattr__(self, "range_offsets_m", pairs)


def _table(name: str, cls: type, fields: Mapping[str, Any] | None) -> dict[str, Any]:
    """A configuration table's fields for ``cls`` (a dataclass); ValueError naming the table
    and an unknown field."""
    import dataclasses

    known = {f.name for f in dataclasses.fields(cls)}
    for key in fields or {}:
        if key not in known:
            raise ValueError(f"[agent.{name}] unknown field {key!r}")
    return dict(fields or {})
