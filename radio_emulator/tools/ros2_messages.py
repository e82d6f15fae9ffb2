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
ellipses are line strips at 1, 2 and 3 sigma (:data:`radio_emulator.tools.view.SIGMAS`), one
namespace per mate, after a ``DELETEALL`` that clears the mates an estimate no longer holds.
Messages are built with the classes of a ``rosbags`` type store and serialised to CDR by it.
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
"""The type store. Humble, Jazzy and Kilted serialise the poses, transforms and diagnostics to
the same bytes; ``visualization_msgs/msg/Marker`` gained texture and mesh fields in Iron, which
a Humble store's Marker lacks (:meth:`Ros2Messages.ellipses` fills the fields its store has)."""
ELLIPSE_POINTS = 48
"""Points of each ellipse's line strip (the first repeated at the end)."""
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


def covariance_6x6(cov_m2) -> list[float]:
    """The row-major 6×6 pose covariance of a 2×2 position covariance [m²]."""
    c = np.zeros((6, 6))
    c[:2, :2] = cov_m2
    for k in range(2, 6):
        c[k, k] = UNOBSERVED_VAR
    return c.reshape(-1).tolist()


def ellipse_outline(
    center_m: Sequence[float], cov_m2: NDArray[np.float64], k: float, points: int = ELLIPSE_POINTS
) -> NDArray[np.float64]:
    """The ``k``-sigma ellipse of a 2x2 covariance around ``center_m`` as a closed polyline,
    shape (points + 1, 2) [m]: ``x(θ) = c + k (a cos θ u + b sin θ v)``, ``a, b`` the semi-axes
    and ``u, v`` their directions (:func:`~rfloc_agent.estimator.ellipse.ellipse_axes`)."""
    major, minor, angle = (float(v[0]) for v in ellipse_axes(np.asarray(cov_m2)[None]))
    theta = np.linspace(0.0, 2.0 * math.pi, points + 1)
    theta[-1] = 0.0  # closed exactly
    ca, sa = math.cos(angle), math.sin(angle)
    x = k * (major * np.cos(theta) * ca - minor * np.sin(theta) * sa)
    y = k * (major * np.cos(theta) * sa + minor * np.sin(theta) * ca)
    return np.stack([x + center_m[0], y + center_m[1]], axis=1)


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
        self._T = self.store.types

    # ------------------------------------------------------------------------------ parts
    def header(self, t_s: float, frame: str):
        """``std_msgs/msg/Header`` stamped ``t_s`` [s] in ``frame``."""
        T = self._T
        ns = round(t_s * 1e9)
        stamp = T["builtin_interfaces/msg/Time"](
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
        )
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def pose(self, x: float, y: float, yaw_rad: float = 0.0):
        """``geometry_msgs/msg/Pose`` at ``(x, y, 0)`` [m] turned by ``yaw_rad`` about z."""
        T = self._T
        q = T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw_rad / 2), w=math.cos(yaw_rad / 2)
        )
        point = T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0)
        return T["geometry_msgs/msg/Pose"](position=point, orientation=q)

    # --------------------------------------------------------------------------- messages
    def pose_array(self, t_s: float, frame: str, pos_m: NDArray[np.float64]):
        """``PoseArray`` of the positions ``pos_m`` (m, 2) [m]."""
        poses = [self.pose(x, y) for x, y in np.asarray(pos_m, dtype=float)]
        return self._T[POSE_ARRAY](header=self.header(t_s, frame), poses=poses)

    def pose_with_covariance(
        self, t_s: float, frame: str, pos_m: Sequence[float], cov_m2: NDArray[np.float64]
    ):
        """``PoseWithCovarianceStamped`` of one position [m] and its 2x2 covariance [m²]."""
        T = self._T
        inner = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=self.pose(*pos_m), covariance=np.array(covariance_6x6(cov_m2))
        )
        return T[POSE_WITH_COVARIANCE](header=self.header(t_s, frame), pose=inner)

    def ellipses(
        self,
        t_s: float,
        frame: str,
        ids: Iterable[int],
        pos_m: NDArray[np.float64],
        cov_m2: NDArray[np.float64],
        skip: int | None = None,
    ):
        """``MarkerArray``: a ``DELETEALL``, then the 1/2/3-sigma line strips of every robot of
        ``ids`` but ``skip`` (namespace ``robot_<j>``, ids 1, 2, 3 by sigma)."""
        T = self._T
        Marker = T["visualization_msgs/msg/Marker"]
        header = self.header(t_s, frame)
        markers = [self._marker(Marker, header, "", 0, Marker.DELETEALL, [])]
        for rid, p, c in zip(ids, np.asarray(pos_m), np.asarray(cov_m2), strict=True):
            if rid == skip:
                continue
            for k in ELLIPSE_SIGMAS:
                outline = ellipse_outline(p, c, k)
                markers.append(
                    self._marker(Marker, header, robot_frame(rid), k, Marker.LINE_STRIP, outline)
                )
        return T[MARKER_ARRAY](markers=markers)

    def transform(self, t_s: float, child: str, translation_m: Sequence[float], yaw_rad: float):
        """``TFMessage`` of one transform ``world`` → ``child``."""
        T = self._T
        rotation = self.pose(0.0, 0.0, yaw_rad).orientation
        transform = T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](
                x=float(translation_m[0]), y=float(translation_m[1]), z=0.0
            ),
            rotation=rotation,
        )
        stamped = T["geometry_msgs/msg/TransformStamped"](
            header=self.header(t_s, WORLD_FRAME), child_frame_id=child, transform=transform
        )
        return T[TF_MESSAGE](transforms=[stamped])

    def diagnostics(self, t_s: float, statuses: Iterable[Status]):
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
        return T[DIAGNOSTIC_ARRAY](header=self.header(t_s, ""), status=out)

    def cdr(self, message, typename: str) -> bytes:
        """``message`` of type ``typename`` as CDR (little-endian, with its encapsulation
        header), as ROS 2 puts it on the wire and in bags."""
        return bytes(self.store.serialize_cdr(message, typename))

    # ------------------------------------------------------------------------- internals
    def _optional(self, typename: str, **fields):
        """A message of ``typename`` if this store has the type, else None."""
        cls = self._T.get(typename)
        return None if cls is None else cls(**fields)

    def _marker(self, Marker, header, ns: str, mid: int, action: int, outline):
        T = self._T
        points = [T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0) for x, y in outline]
        # solid colours by sigma: 1 (opaque) to 3 (faint)
        alpha = {0: 0.0, 1: 0.9, 2: 0.6, 3: 0.35}.get(mid, 0.5)
        fields = dict(
            header=header,
            ns=ns,
            id=mid,
            type=Marker.LINE_STRIP,
            action=action,
            pose=self.pose(0.0, 0.0),
            scale=T["geometry_msgs/msg/Vector3"](x=0.03, y=0.0, z=0.0),
            color=T["std_msgs/msg/ColorRGBA"](r=0.1, g=0.45, b=0.95, a=alpha),
            lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            frame_locked=False,
            points=points,
            colors=[],
            texture_resource="",
            texture=self._optional(
                "sensor_msgs/msg/CompressedImage",
                header=self.header(0.0, ""),
                format="",
                data=np.zeros(0, dtype=np.uint8),
            ),
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=self._optional(
                "visualization_msgs/msg/MeshFile", filename="", data=np.zeros(0, dtype=np.uint8)
            ),
            mesh_use_embedded_materials=False,
        )
        return Marker(**{k: v for k, v in fields.items() if k in Marker.__dataclass_fields__})
