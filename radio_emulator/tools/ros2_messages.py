"""rfloc's estimates and truth as standard ROS 2 messages (``docs/design.md`` §6.3): the one home
of the topics, their types and how each message is built, for the bag export
(:mod:`radio_emulator.tools.ros2_bag`) and any live ROS 2 face.

Topics, per robot ``i`` (frame ``robot_<i>``; ROS 2 has no tf_prefix, so frames are prefixed,
REP-105 names otherwise):

=================================  =============================================  ===========
topic                              type                                           frame
=================================  =============================================  ===========
``/robot_<i>/estimate``            ``geometry_msgs/msg/PoseArray``                ``robot_<i>``
``/robot_<i>/mates/robot_<j>``     ``geometry_msgs/msg/PoseWithCovarianceStamped``  ``robot_<i>``
``/robot_<i>/ellipses``            ``visualization_msgs/msg/MarkerArray``         ``robot_<i>``
``/truth``                         ``geometry_msgs/msg/PoseArray``                ``world``
``/tf``                            ``tf2_msgs/msg/TFMessage``                     ``world``
``/diagnostics``                   ``diagnostic_msgs/msg/DiagnosticArray``        --
=================================  =============================================  ===========

A mate's covariance is its 2x2 block in place in the 6x6 pose covariance (x, y), with
:data:`UNOBSERVED_VAR` on z, roll, pitch and yaw: never zeros, which RViz mishandles. The
ellipses at 1, 2 and 3 sigma are flat cylinders (``CYLINDER`` markers: diameters ``2 k a`` and
``2 k b`` along the ellipse's axes, turned by its angle, :data:`ELLIPSE_THICKNESS_M` high, fainter
with ``k``), one namespace per mate, after a ``DELETEALL`` (or ``DELETE`` markers) that clears
the mates an estimate no longer holds: the ellipse in a few numbers, where a line strip took 49
points (and most of the face's CPU).
Messages are built with the classes of a ``rosbags`` type store, from the numbers on the wire
(stamps as seconds and nanoseconds, turns as quaternions), and serialised to CDR by it;
:mod:`radio_emulator.tools.ros2_cdr` gives their bytes at a live face's rate.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.ellipse import ellipse_axes

UNOBSERVED_VAR = 1e6
"""Variance given to the axes a 2-D estimate does not observe (z, roll, pitch, yaw) [m², rad²]."""
STORE = "ROS2_JAZZY"
"""The type store. Humble, Jazzy and Kilted serialise every type rfloc publishes to the same
bytes: ``visualization_msgs/msg/Marker`` has its texture and mesh fields since Humble
(ros2/common_interfaces #153; Jazzy adds only the constant ``ARROW_STRIP``). Foxy's and
Galactic's Marker lacks them (:meth:`Ros2Messages.ellipses` fills the fields its store has)."""
STORES = {"jazzy": "ROS2_JAZZY", "humble": "ROS2_HUMBLE"}
"""The type store of each ROS 2 format (:data:`radio_emulator.tools.rmw_zenoh.DISTROS`): each
format's messages are its own distro's definitions (the same bytes, :data:`STORE`)."""
ELLIPSE_THICKNESS_M = 0.01
"""Height of an ellipse's cylinder [m]."""
ELLIPSE_ALPHA = {1: 0.45, 2: 0.25, 3: 0.12}
"""Opacity of the 1, 2 and 3-sigma ellipses (as the live view draws them)."""
ELLIPSE_SIGMAS = (1, 2, 3)
"""The confidence ellipses drawn around every mate [standard deviations]."""

POSE_ARRAY = "geometry_msgs/msg/PoseArray"
POSE_WITH_COVARIANCE = "geometry_msgs/msg/PoseWithCovarianceStamped"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
TYPES = (POSE_ARRAY, POSE_WITH_COVARIANCE, MARKER_ARRAY, TF_MESSAGE, DIAGNOSTIC_ARRAY)
"""Every message type rfloc publishes."""

WORLD_FRAME = "world"


def robot_frame(robot: int) -> str:
    """The frame of robot ``robot``'s estimates: ``robot_<id>``."""
    return f"robot_{robot}"


def estimate_topic(robot: int) -> str:
    """The topic of robot ``robot``'s estimate (PoseArray)."""
    return f"/{robot_frame(robot)}/estimate"


def mate_topic(robot: int, mate: int) -> str:
    """The topic of ``mate`` as robot ``robot`` sees it (PoseWithCovarianceStamped)."""
    return f"/{robot_frame(robot)}/mates/{robot_frame(mate)}"


def ellipses_topic(robot: int) -> str:
    """The topic of robot ``robot``'s confidence ellipses (MarkerArray)."""
    return f"/{robot_frame(robot)}/ellipses"


TRUTH_TOPIC = "/truth"
TF_TOPIC = "/tf"
DIAGNOSTICS_TOPIC = "/diagnostics"


_UNOBSERVED_6x6 = np.diag([0.0, 0.0] + [UNOBSERVED_VAR] * 4).reshape(-1)
_XY = [0, 1, 6, 7]
"""Where the x/y block sits in the row-major 6x6."""


def covariance_6x6(cov_m2) -> NDArray[np.float64]:
    """The row-major 6×6 pose covariance (36,) of a 2×2 position covariance [m²]."""
    c = _UNOBSERVED_6x6.copy()
    c[_XY] = np.asarray(cov_m2, dtype=float).reshape(-1)
    return c


ELLIPSE_NUMBERS = 4 + 2 * len(ELLIPSE_SIGMAS)
"""Numbers per robot of :func:`ellipse_numbers`."""


def stamp(t_s: float) -> tuple[int, int]:
    """``builtin_interfaces/msg/Time`` of ``t_s`` [s]: whole seconds and nanoseconds."""
    return divmod(round(t_s * 1e9), 1_000_000_000)


def yaw_quaternion(yaw_rad: float) -> tuple[float, float]:
    """``(qz, qw)`` of the unit quaternion ``(0, 0, qz, qw)`` turning by ``yaw_rad`` about z."""
    if yaw_rad == 0.0:
        return 0.0, 1.0
    return math.sin(yaw_rad / 2), math.cos(yaw_rad / 2)


def ellipse_numbers(
    ids: Iterable[int],
    pos_m: NDArray[np.float64],
    cov_m2: NDArray[np.float64],
    skip: int | None = None,
) -> tuple[tuple[int, ...], list[float]]:
    """What the ellipses of the robots ``ids`` but ``skip`` are drawn from: the robots drawn
    and, per robot, :data:`ELLIPSE_NUMBERS` numbers: its position ``x, y`` [m] (``pos_m``,
    shape (n, 2)), the quaternion ``qz, qw`` of its major axis's angle, then for each sigma
    ``k`` of :data:`ELLIPSE_SIGMAS` the diameters ``2 k a`` and ``2 k b`` [m] of its
    covariance's ellipse (``cov_m2``, shape (n, 2, 2), [m²])."""
    pos = np.asarray(pos_m, dtype=float).tolist()
    major, minor, angle = (v.tolist() for v in ellipse_axes(np.asarray(cov_m2, dtype=float)))
    drawn: list[int] = []
    numbers: list[float] = []
    for k, rid in enumerate(ids):
        if rid == skip:
            continue
        drawn.append(rid)
        numbers += pos[k]
        numbers += yaw_quaternion(angle[k])
        for sigma in ELLIPSE_SIGMAS:
            numbers += (2 * sigma * major[k], 2 * sigma * minor[k])
    return tuple(drawn), numbers


LEVELS = {"OK": 0, "WARN": 1, "ERROR": 2, "STALE": 3}
"""``diagnostic_msgs/msg/DiagnosticStatus`` levels by name."""


@dataclass(frozen=True)
class Status:
    """One entry of the team's diagnostics: a name, a level (``OK``, ``WARN``, ``ERROR``,
    ``STALE``), a message and key/value pairs."""

    name: str
    level: str
    message: str
    values: tuple[tuple[str, str], ...] = ()


class Ros2Messages:
    """Builds rfloc's ROS 2 messages with the classes of one type store.

    Parameters
    ----------
    store : str
        A ``rosbags.typesys.Stores`` member's name.
    """

    def __init__(self, store: str = STORE) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(getattr(Stores, store))
        self._T = T = self.store.types
        self._Quaternion, self._Point, self._Pose = (
            T["geometry_msgs/msg/Quaternion"],
            T["geometry_msgs/msg/Point"],
            T["geometry_msgs/msg/Pose"],
        )
        self._origin = self.pose(0.0, 0.0)
        # the parts every marker shares, built once
        self._marker_fields = set(T["visualization_msgs/msg/Marker"].__dataclass_fields__)
        self._zero3 = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        self._forever = T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
        ColorRGBA = T["std_msgs/msg/ColorRGBA"]
        self._colours = {0: ColorRGBA(r=0.0, g=0.0, b=0.0, a=0.0)} | {
            k: ColorRGBA(r=0.1, g=0.4, b=0.9, a=a) for k, a in ELLIPSE_ALPHA.items()
        }
        self._no_texture = self._optional(
            "sensor_msgs/msg/CompressedImage",
            header=self.header(0, 0, ""),
            format="",
            data=np.zeros(0, dtype=np.uint8),
        )
        self._no_mesh = self._optional(
            "visualization_msgs/msg/MeshFile", filename="", data=np.zeros(0, dtype=np.uint8)
        )

    # ------------------------------------------------------------------------------ parts
    def header(self, sec: int, nanosec: int, frame: str):
        """``std_msgs/msg/Header`` stamped ``sec`` s + ``nanosec`` ns in ``frame``."""
        T = self._T
        stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def pose(self, x: float, y: float, qz: float = 0.0, qw: float = 1.0):
        """``geometry_msgs/msg/Pose`` at ``(x, y, 0)`` [m], turned about z by the unit
        quaternion ``(0, 0, qz, qw)`` (:func:`yaw_quaternion`)."""
        q = self._Quaternion(x=0.0, y=0.0, z=qz, w=qw)
        return self._Pose(position=self._Point(x=x, y=y, z=0.0), orientation=q)

    # --------------------------------------------------------------------------- messages
    def pose_array(self, sec: int, nanosec: int, frame: str, xy_m: Sequence[float]):
        """``PoseArray`` of the positions ``xy_m`` = ``(x0, y0, x1, y1, ...)`` [m]."""
        poses = [self.pose(xy_m[k], xy_m[k + 1]) for k in range(0, len(xy_m), 2)]
        return self._T[POSE_ARRAY](header=self.header(sec, nanosec, frame), poses=poses)

    def pose_with_covariance(
        self, sec: int, nanosec: int, frame: str, x: float, y: float, *cov_m2: float
    ):
        """``PoseWithCovarianceStamped`` of one position ``(x, y)`` [m] and its 2x2 covariance
        ``cov_m2`` = ``(c_xx, c_xy, c_yx, c_yy)`` [m²] (:func:`covariance_6x6`)."""
        T = self._T
        inner = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=self.pose(x, y), covariance=covariance_6x6(cov_m2)
        )
        return T[POSE_WITH_COVARIANCE](header=self.header(sec, nanosec, frame), pose=inner)

    def ellipses(
        self,
        sec: int,
        nanosec: int,
        frame: str,
        drawn: Sequence[int],
        numbers: Sequence[float],
        clear: bool = True,
        gone: Iterable[int] = (),
    ):
        """``MarkerArray``: a ``DELETEALL`` if ``clear``, a ``DELETE`` of the ellipses of each
        robot of ``gone``, then the 1/2/3-sigma ellipses of every robot of ``drawn`` as flat
        cylinders (namespace ``robot_<j>``, ids 1, 2, 3 by sigma), from ``numbers``
        (:func:`ellipse_numbers`: per robot ``x, y, qz, qw`` and per sigma the two diameters).

        A bag clears in every array (a player may seek); a live face clears in its first and
        then deletes only the mates an estimate no longer holds, since every marker it sends
        replaces the one of its namespace and id."""
        T = self._T
        Marker, Vector3 = T["visualization_msgs/msg/Marker"], T["geometry_msgs/msg/Vector3"]
        header = self.header(sec, nanosec, frame)
        markers = []
        if clear:
            markers.append(
                self._marker(Marker, header, "", 0, Marker.DELETEALL, self._origin, None)
            )
        for rid in gone:
            markers += [
                self._marker(Marker, header, robot_frame(rid), k, Marker.DELETE, self._origin, None)
                for k in ELLIPSE_SIGMAS
            ]
        per = ELLIPSE_NUMBERS
        for k_rid, rid in enumerate(drawn):
            x, y, qz, qw, *diameters = numbers[per * k_rid : per * (k_rid + 1)]
            pose = self.pose(x, y, qz, qw)
            for n, k in enumerate(ELLIPSE_SIGMAS):
                scale = Vector3(x=diameters[2 * n], y=diameters[2 * n + 1], z=ELLIPSE_THICKNESS_M)
                markers.append(
                    self._marker(Marker, header, robot_frame(rid), k, Marker.ADD, pose, scale)
                )
        return T[MARKER_ARRAY](markers=markers)

    def transform(
        self, sec: int, nanosec: int, child: str, x: float, y: float, qz: float, qw: float
    ):
        """``TFMessage`` of one transform ``world`` → ``child``: translated by ``(x, y, 0)``
        [m], turned by the quaternion ``(0, 0, qz, qw)``."""
        T = self._T
        transform = T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
            rotation=self.pose(0.0, 0.0, qz, qw).orientation,
        )
        stamped = T["geometry_msgs/msg/TransformStamped"](
            header=self.header(sec, nanosec, WORLD_FRAME),
            child_frame_id=child,
            transform=transform,
        )
        return T[TF_MESSAGE](transforms=[stamped])

    def diagnostics(self, sec: int, nanosec: int, statuses: Iterable[Status]):
        """``DiagnosticArray`` of ``statuses``."""
        T = self._T
        KeyValue, DiagnosticStatus = (
            T["diagnostic_msgs/msg/KeyValue"],
            T["diagnostic_msgs/msg/DiagnosticStatus"],
        )
        out = []
        for s in statuses:
            level = LEVELS.get(s.level)
            if level is None:
                raise ValueError(f"unknown diagnostic level {s.level!r}")
            out.append(
                DiagnosticStatus(
                    level=level,
                    name=s.name,
                    message=s.message,
                    hardware_id="",
                    values=[KeyValue(key=k, value=v) for k, v in s.values],
                )
            )
        return T[DIAGNOSTIC_ARRAY](header=self.header(sec, nanosec, ""), status=out)

    def cdr(self, message, typename: str) -> bytes:
        """``message`` of type ``typename`` as CDR (little-endian, with its encapsulation
        header), as ROS 2 puts it on the wire and in bags."""
        return bytes(self.store.serialize_cdr(message, typename, little_endian=True))

    # ------------------------------------------------------------------------- internals
    def _optional(self, typename: str, **fields):
        """A message of ``typename`` if this store has the type, else None."""
        cls = self._T.get(typename)
        return None if cls is None else cls(**fields)

    def _marker(self, Marker, header, ns: str, mid: int, action: int, pose, scale):
        fields = dict(
            header=header,
            ns=ns,
            id=mid,
            type=Marker.CYLINDER,
            action=action,
            pose=pose,
            scale=scale if scale is not None else self._zero3,
            color=self._colours[mid],
            lifetime=self._forever,
            frame_locked=False,
            points=[],
            colors=[],
            texture_resource="",
            texture=self._no_texture,
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=self._no_mesh,
            mesh_use_embedded_materials=False,
        )
        return Marker(**{k: v for k, v in fields.items() if k in self._marker_fields})
