"""The team as ROS 2 sees it, sans I/O (``docs/design.md`` §6.3): each decoded estimate, truth and
placement becomes the samples that ``rmw_zenoh`` would put (key, CDR payload, attachment), and
the liveliness tokens of one ROS 2 node and its publishers are kept up to date, so that ROS 2
nodes on ``rmw_zenoh`` receive rfloc's topics and ``ros2 node list`` / ``ros2 topic list``
show them. A shell (a Zenoh session) puts the samples and declares the tokens.

Per robot ``i`` (:mod:`radio_emulator.tools.ros2_messages` has the topics): the estimate as the
agent published it (``PoseArray`` in ``robot_<i>``; positions and covariances unchanged, so a
ROS 2 subscriber gets the agents' numbers), a ``PoseWithCovarianceStamped`` per mate, the
mates' ellipses (at most every :data:`ELLIPSES_EVERY_S` of run time); the truth (``/truth`` in
``world``) and, from the scoring's alignment while truth comes, ``/tf`` ``world`` →
``robot_<i>``. An estimate whose least-squares alignment to the truth is a mirror image has no
rotation that places it: its ``/tf`` is left out (counted).
"""

from __future__ import annotations

import hashlib
import math
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from radio_emulator.tools import rmw_zenoh as rz
from radio_emulator.tools.ros2_cdr import Ros2Encoder
from radio_emulator.tools.ros2_messages import (
    DIAGNOSTIC_ARRAY,
    DIAGNOSTICS_TOPIC,
    MARKER_ARRAY,
    POSE_ARRAY,
    POSE_WITH_COVARIANCE,
    STORES,
    TF_MESSAGE,
    TF_TOPIC,
    TRUTH_TOPIC,
    WORLD_FRAME,
    Status,
    ellipses_topic,
    estimate_topic,
    mate_topic,
    robot_frame,
)
from radio_emulator.tools.view import RunningFigures
from rfloc_agent.wire.messages import Estimate, Truth

NODE_NAME = "rfloc"
"""The ROS 2 node's default name."""
TRUTH_KEPT = 256
"""Truths of recent slots kept to place estimates that come after a later slot's truth."""
WAITING = 1024
"""Estimates kept waiting for their slot's truth (the oldest go first)."""
ELLIPSES_EVERY_S = 0.2
"""Each robot's ellipses are published at most once per this much run time [s] (5 Hz): a
view's markers need no more, and a ROS 2 side pays for each MarkerArray it draws."""
LIVE_WINDOW_S = 2.0
"""A robot whose estimate came within this time [s] counts as live in the diagnostics."""


class Placement(NamedTuple):
    """An estimate placed over its slot's truth, as :func:`radio_emulator.tools.view.view_of`
    places it (the same least-squares alignment), with only what the face needs: the
    transform of its frame and its scores (for :class:`RunningFigures`)."""

    src: int
    slot: int
    t: float
    mirrored: bool
    translation_m: NDArray[np.float64]
    yaw_rad: float
    error_m: dict[int, float]
    mahalanobis2: NDArray[np.float64]


def place(est: Estimate, truth: Truth) -> Placement | None:
    """``est`` placed over ``truth`` (of its slot), None for a robot still alone: the truth
    aligned to the estimate about the estimating robot, mirror image allowed (the scoring's
    least-squares frame), in closed form for these few robots.

    With ``X`` the truth about the estimating robot and ``L`` the estimate (m, 2), the rotation
    ``R(θ)`` that minimises ``Σ |L_k - R X_k|²`` has ``θ = atan2(b, a)``, ``a = Σ X·L``,
    ``b = Σ X × L``; the mirror image (``x`` negated) likewise, and the better of the two is
    kept. Plain floats: for a handful of robots numpy's per-call cost is most of the work.
    """
    ids = est.ids
    if len(ids) < 2:
        return None
    row = {rid: k for k, rid in enumerate(truth.ids)}
    world = truth.pos_m.tolist()
    i = ids.index(est.src)
    xi, yi = world[row[est.src]]
    X = [(world[row[r]][0] - xi, world[row[r]][1] - yi) for r in ids]
    L = est.pos_m.tolist()
    a = b = am = bm = 0.0
    for (x, y), (lx, ly) in zip(X, L, strict=True):
        a += x * lx + y * ly
        b += x * ly - y * lx
        am += -x * lx + y * ly
        bm += -x * ly - y * lx
    mirrored = math.hypot(am, bm) > math.hypot(a, b)
    angle = math.atan2(bm, am) if mirrored else math.atan2(b, a)
    sign = -1.0 if mirrored else 1.0
    c, s = math.cos(angle), math.sin(angle)
    C = est.cov_m2.tolist()
    error_m: dict[int, float] = {}
    m2: list[float] = []
    for k, ((x, y), (lx, ly)) in enumerate(zip(X, L, strict=True)):
        if k == i:
            continue
        ex = lx - (sign * x * c - y * s)
        ey = ly - (sign * x * s + y * c)
        error_m[ids[k]] = math.hypot(ex, ey)
        (c00, c01), (c10, c11) = C[k]
        det = c00 * c11 - c01 * c10
        det = det if det > 1e-24 else 1e-24
        m2.append((c11 * ex * ex - (c01 + c10) * ex * ey + c00 * ey * ey) / det)
    return Placement(
        est.src,
        est.slot,
        est.t,
        mirrored,
        np.array([xi, yi]),
        math.atan2(-s, c),
        error_m,
        np.array(m2),
    )


class Publication(NamedTuple):
    """One sample to put: its key, CDR payload and rmw_zenoh attachment, and what it is."""

    key: str
    payload: bytes
    attachment: bytes
    topic: str
    typename: str


@dataclass
class _Publisher:
    entity_id: int
    key: str
    gid: bytes
    sequence: int = 0


@dataclass
class FaceStats:
    """What the face has published and left out."""

    published: int = 0
    mirrored_tf_skipped: int = 0
    topics: int = 0
    per_type: dict[str, int] = field(default_factory=dict)


class Ros2Face:
    """One ROS 2 node that publishes a team's topics.

    Parameters
    ----------
    session : str
        The Zenoh session's id (hex), as the tokens name it.
    domain : int
        ``ROS_DOMAIN_ID``.
    namespace : str
        The node's namespace (``/`` for none); topics stay absolute.
    node_name : str
    distro : str
        ``jazzy`` (type hashes in keys and tokens) or ``humble`` (``TypeHashNotSupported``;
        the messages of Humble's type store, which serialises them to the same bytes).
    qos : rmw_zenoh.Qos, optional
        The publishers' QoS as the tokens announce it (default: reliable, volatile, keep all,
        as the shell publishes: ``BLOCK``).
    """

    def __init__(
        self,
        session: str,
        domain: int = 0,
        namespace: str = "/",
        node_name: str = NODE_NAME,
        distro: str = "jazzy",
        qos: rz.Qos | None = None,
    ) -> None:
        rz.check_distro(distro)
        if not 0 <= domain <= 232:
            raise ValueError(f"ROS_DOMAIN_ID must be in [0, 232], got {domain}")
        if not namespace.startswith("/"):
            raise ValueError(f"a ROS 2 namespace starts with /, got {namespace!r}")
        self.distro = distro
        self.node = rz.Node(domain, session, 0, namespace, node_name)
        self.qos = rz.Qos(history=rz.KEEP_ALL) if qos is None else qos
        self.build = Ros2Encoder(STORES[distro])
        self.stats = FaceStats()
        self._publishers: dict[str, _Publisher] = {}
        self._new_tokens: list[str] = [self.node.token()]
        self.stamp_offset_s = 0.0
        """Added to the run's time in every header [s]: 0 in lockstep (virtual time); in
        realtime the shell sets the wall clock's offset."""
        self.figures = RunningFigures()
        self.team: tuple[int, ...] = ()
        self._truth: dict[int, Truth] = {}
        self._truth_order: deque[int] = deque()
        self._waiting: deque[Estimate] = deque(maxlen=WAITING)
        self._heard: dict[int, float] = {}
        self._ellipses_at: dict[int, float] = {}
        self._drawn: dict[int, set[int]] = {}
        """The mates whose ellipses each robot's markers hold (the first array clears)."""

    # ------------------------------------------------------------------------------ events
    def on_estimate(self, est: Estimate, now_ns: int) -> list[Publication]:
        """The samples of robot ``est.src``'s estimate, as the agent published it, and its
        ``/tf`` once its slot's truth is known (:meth:`on_truth` gives it otherwise)."""
        self._heard[est.src] = now_ns / 1e9
        if len(est.ids) < 2:
            self.figures.alone(est)
            return []
        out = self._estimate_samples(est, now_ns)
        truth = self._truth.get(est.slot)
        if truth is None:
            self._waiting.append(est)
        else:
            out += self._placed(est, truth, now_ns)
        return out

    def _estimate_samples(self, est: Estimate, now_ns: int) -> list[Publication]:
        t = est.t + self.stamp_offset_s
        frame = robot_frame(est.src)
        pos = np.asarray(est.pos_m, dtype=float)
        cov = np.asarray(est.cov_m2, dtype=float)
        b = self.build
        out = [
            self._sample(estimate_topic(est.src), POSE_ARRAY, b.pose_array(t, frame, pos), now_ns)
        ]
        for rid, p, c in zip(est.ids, pos, cov, strict=True):
            if rid != est.src:
                msg = b.pose_with_covariance(t, frame, p, c)
                out.append(
                    self._sample(mate_topic(est.src, rid), POSE_WITH_COVARIANCE, msg, now_ns)
                )
        last = self._ellipses_at.get(est.src)
        if last is None or est.t - last >= ELLIPSES_EVERY_S - 1e-9 or est.t < last:
            self._ellipses_at[est.src] = est.t
            drawn = self._drawn.get(est.src)
            mates = set(est.ids) - {est.src}
            gone = () if drawn is None else sorted(drawn - mates)
            self._drawn[est.src] = mates
            markers = b.ellipses(
                t, frame, est.ids, pos, cov, est.src, clear=drawn is None, gone=gone
            )
            out.append(self._sample(ellipses_topic(est.src), MARKER_ARRAY, markers, now_ns))
        return out

    def on_truth(self, truth: Truth, now_ns: int) -> list[Publication]:
        """The sample of a slot's truth (``/truth``, in ``world``), and the ``/tf`` of the
        estimates of that slot that came before it."""
        self.team = truth.ids
        self._truth[truth.slot] = truth
        self._truth_order.append(truth.slot)
        while len(self._truth_order) > TRUTH_KEPT:
            self._truth.pop(self._truth_order.popleft(), None)
        self.figures.slot_started(truth.slot, truth.ids)
        msg = self.build.pose_array(truth.t + self.stamp_offset_s, WORLD_FRAME, truth.pos_m)
        out = [self._sample(TRUTH_TOPIC, POSE_ARRAY, msg, now_ns)]
        for est in [e for e in self._waiting if e.slot == truth.slot]:
            self._waiting.remove(est)
            out += self._placed(est, truth, now_ns)
        return out

    def _placed(self, est: Estimate, truth: Truth, now_ns: int) -> list[Publication]:
        """``/tf`` ``world`` → ``robot_<src>`` of an estimate placed over its slot's truth
        (:func:`place`), and the estimate counted in the figures; no ``/tf`` for a mirror
        image, which no rotation places."""
        view = place(est, truth)
        if view is None:
            return []
        self.figures.add(view)
        if view.mirrored:
            self.stats.mirrored_tf_skipped += 1
            return []
        tf = self.build.transform(
            view.t + self.stamp_offset_s, robot_frame(view.src), view.translation_m, view.yaw_rad
        )
        return [self._sample(TF_TOPIC, TF_MESSAGE, tf, now_ns)]

    def health(self, now_s: float) -> list[Status]:
        """The team's health at ``now_s`` (the shell's clock, as ``now_ns`` / 1e9): robots
        live, estimates missing and late, coverage so far."""
        team = self.team or tuple(sorted(self._heard))
        live = [r for r in team if now_s - self._heard.get(r, -1e18) <= LIVE_WINDOW_S]
        f = self.figures
        level = "OK" if len(live) == len(team) and team else ("ERROR" if not live else "WARN")
        coverage = {k: f.coverage(k) for k in (1, 2, 3)}
        values = [
            ("robots", " ".join(map(str, team))),
            ("live", " ".join(map(str, live))),
            ("missing estimates", str(f.missing)),
            ("late estimates", str(f.late)),
            ("mirrored transforms left out", str(self.stats.mirrored_tf_skipped)),
        ] + [
            (f"coverage {k} sigma", "-" if c is None else f"{100 * c:.1f} %")
            for k, c in coverage.items()
        ]
        return [
            Status(
                "rfloc: team",
                level,
                f"{len(live)} of {len(team)} robots live",
                tuple(values),
            )
        ]

    def diagnostics(self, now_ns: int, t_s: float | None = None) -> Publication:
        """The team's health (:meth:`health`) as one ``DiagnosticArray`` stamped ``t_s`` [s]
        (default: ``now_ns``)."""
        now_s = now_ns / 1e9
        msg = self.build.diagnostics(now_s if t_s is None else t_s, self.health(now_s))
        return self._sample(DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY, msg, now_ns)

    def on_team(self, team: tuple[int, ...]) -> None:
        """Announce every topic of a team of robots ``team`` before its first sample (as the
        run's description names the team), so that ROS 2 lists them from the start."""
        topics = [(TRUTH_TOPIC, POSE_ARRAY), (TF_TOPIC, TF_MESSAGE)]
        topics.append((DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY))
        for rid in team:
            topics.append((estimate_topic(rid), POSE_ARRAY))
            topics += [(mate_topic(rid, j), POSE_WITH_COVARIANCE) for j in team if j != rid]
            topics.append((ellipses_topic(rid), MARKER_ARRAY))
        for topic, typename in topics:
            self._publisher(topic, typename)

    def take_new_tokens(self) -> list[str]:
        """The liveliness tokens to declare since the last call: the node's first, then one
        per publisher as its topic first appears."""
        out, self._new_tokens = self._new_tokens, []
        return out

    @property
    def topics(self) -> dict[str, str]:
        """Every topic published so far, and its key."""
        return {topic: p.key for topic, p in self._publishers.items()}

    # ---------------------------------------------------------------------------- internals
    def _publisher(self, topic: str, typename: str) -> _Publisher:
        pub = self._publishers.get(topic)
        if pub is None:
            entity = len(self._publishers) + 1  # the node is entity 0
            key = rz.topic_key(self.node.domain, topic, typename, self.distro)
            gid = hashlib.blake2b(
                f"{self.node.session}/{entity}".encode(), digest_size=rz.GID_SIZE
            ).digest()
            pub = self._publishers[topic] = _Publisher(entity, key, gid)
            self._new_tokens.append(
                self.node.publisher_token(entity, topic, typename, self.qos, self.distro)
            )
            self.stats.topics += 1
        return pub

    def _sample(self, topic: str, typename: str, payload: bytes, now_ns: int) -> Publication:
        pub = self._publisher(topic, typename)
        pub.sequence += 1
        attachment = rz.Attachment(pub.sequence, int(now_ns), pub.gid).encode()
        self.stats.published += 1
        self.stats.per_type[typename] = self.stats.per_type.get(typename, 0) + 1
        return Publication(pub.key, payload, attachment, topic, typename)
