"""ROS 2 over Zenoh as ``rmw_zenoh`` writes it, sans I/O (``docs/design.md`` §6.3): key
expressions, type hashes, the attachment of every sample, and the liveliness tokens by which
ROS 2 discovers nodes and publishers.

The format is that of ``rmw_zenoh_cpp`` in ROS 2 **Jazzy** as the independent
``zenoh-ros2-sdk`` writes it (PyPI, 0.1.8; tested by its authors against a Jazzy with
``rmw_zenoh``), and the tests check ours against it and against the examples and words of
rmw_zenoh's design document (``docs/design.md``, github.com/ros2/rmw_zenoh @
2feea92b2e423b74ae2a4c0171c56ac851db45af); the attachment is also as
``rmw_zenoh_cpp/src/detail/attachment_helpers.cpp`` serialises it (@
534747dca92adf15e1b1b975123037ca278db5ba: two int64 and a 16-byte array through zenoh-ext):

* **data key** ``<domain>/<topic without its leading />/<DDS type>/<type hash>``, the DDS type
  ``pkg::msg::dds_::Type_`` and the type hash ``RIHS01_<sha256>`` (REP-2016). ROS 2 Humble has
  no type hashes: its keys carry ``TypeHashNotSupported`` there (``distro="humble"``);
* **attachment** of every put: the sequence number (int64, little-endian), the source time
  stamp (int64 ns), then the 16-byte publisher GID after its length (one byte, 16: the varint
  of zenoh-ext's serialisation of a fixed array);
* **liveliness tokens** ``@ros2_lv/<domain>/<session id>/<node id>/<entity id>/<kind>/<enclave>/
  <namespace>/<node>[/<topic>/<DDS type>/<type hash>/<QoS>]``, kind ``NN`` (node) or ``MP``
  (publisher), ``/`` inside a name written ``%`` and an empty namespace or enclave as ``%``;
* **QoS** ``<reliability>:<durability>:<history kind>,<depth>:<deadline s>,<ns>:<lifespan s>,
  <ns>:<liveliness kind>,<lease s>,<ns>``, each field empty where it is ROS 2's default
  (reliable, volatile, keep last), so that the default profile with depth 10 is ``::,10:,:,:,,``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import lru_cache

ADMIN_SPACE = "@ros2_lv"
"""The key space of rmw_zenoh's liveliness tokens."""
DISTROS = ("jazzy", "humble")
"""The ROS 2 formats offered: Jazzy (and later, with type hashes) and Humble (without)."""
GID_SIZE = 16
"""Bytes of a publisher's GID (``RMW_GID_STORAGE_SIZE`` since Iron)."""
HUMBLE_HASH = "TypeHashNotSupported"
"""What Humble's rmw_zenoh writes where later distros write the type hash."""

RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2


def dds_type_name(typename: str) -> str:
    """``pkg/msg/Type`` as DDS names it: ``pkg::msg::dds_::Type_``."""
    package, kind, name = _split_type(typename)
    return f"{package}::{kind}::dds_::{name}_"


@lru_cache(maxsize=64)
def type_hash(typename: str, distro: str = "jazzy") -> str:
    """The RIHS01 type hash of ``typename`` in ``distro``'s message definitions (the rosbags
    type store of Jazzy computes it, REP-2016), or :data:`HUMBLE_HASH` for Humble."""
    check_distro(distro)
    _split_type(typename)
    if distro == "humble":
        return HUMBLE_HASH
    from rosbags.typesys import Stores, get_typestore

    return str(get_typestore(Stores.ROS2_JAZZY).hash_rihs01(typename))


def topic_key(domain: int, topic: str, typename: str, distro: str = "jazzy") -> str:
    """The key expression of ``topic`` (a fully qualified ROS 2 name, ``/robot_1/estimate``)
    carrying ``typename`` on domain ``domain``."""
    _check_topic(topic)
    return f"{domain}/{topic.lstrip('/')}/{dds_type_name(typename)}/{type_hash(typename, distro)}"


def mangle(name: str) -> str:
    """A ROS 2 name as one key chunk: ``/`` written ``%``; empty (or ``/``) is ``%``."""
    return "%" if name in ("", "/") else name.replace("/", "%")


@dataclass(frozen=True)
class Qos:
    """A publisher's QoS, as far as the liveliness token says it (defaults: ROS 2's)."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 10

    def encode(self) -> str:
        """The token's QoS chunk (module docstring); fields equal to ROS 2's defaults empty."""
        reliability = "" if self.reliability == RELIABLE else str(self.reliability)
        durability = "" if self.durability == VOLATILE else str(self.durability)
        if self.history == KEEP_ALL:
            history = f"{KEEP_ALL},"
        else:
            history = f",{self.depth}"
        return f"{reliability}:{durability}:{history}:,:,:,,"


@dataclass(frozen=True)
class Node:
    """A ROS 2 node as rmw_zenoh announces it.

    Attributes
    ----------
    domain : int
        ``ROS_DOMAIN_ID``.
    session : str
        The Zenoh session's id, as Zenoh prints it (hex).
    node_id : int
        The node's number within the session.
    namespace, name : str
        ``/`` for no namespace; the node's name.
    enclave : str
        The SROS enclave ("" for none).
    """

    domain: int
    session: str
    node_id: int
    namespace: str
    name: str
    enclave: str = ""

    def token(self) -> str:
        """The node's liveliness token (kind ``NN``)."""
        return self._prefix(self.node_id, "NN")

    def publisher_token(
        self, entity_id: int, topic: str, typename: str, qos: Qos, distro: str = "jazzy"
    ) -> str:
        """The liveliness token of this node's publisher ``entity_id`` of ``topic``."""
        _check_topic(topic)
        return (
            f"{self._prefix(entity_id, 'MP')}/{mangle(topic)}/{dds_type_name(typename)}/"
            f"{type_hash(typename, distro)}/{qos.encode()}"
        )

    def _prefix(self, entity_id: int, kind: str) -> str:
        return (
            f"{ADMIN_SPACE}/{self.domain}/{self.session}/{self.node_id}/{entity_id}/{kind}/"
            f"{mangle(self.enclave)}/{mangle(self.namespace)}/{mangle(self.name)}"
        )


@dataclass(frozen=True)
class Attachment:
    """What rmw_zenoh attaches to every sample: sequence number, source time stamp [ns] and
    the publisher's GID (:data:`GID_SIZE` bytes)."""

    sequence_number: int
    timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        """``<q sequence><q timestamp><u8 16><16 bytes GID>``."""
        if len(self.gid) != GID_SIZE:
            raise ValueError(f"a GID has {GID_SIZE} bytes, got {len(self.gid)}")
        return struct.pack("<qqB", self.sequence_number, self.timestamp_ns, GID_SIZE) + self.gid

    @classmethod
    def decode(cls, data: bytes) -> Attachment:
        """The attachment of ``data``; ValueError when it is not one."""
        size = 17 + GID_SIZE
        if len(data) != size or data[16] != GID_SIZE:
            raise ValueError(f"an attachment has {size} bytes with a GID of {GID_SIZE}")
        seq, ts, _ = struct.unpack_from("<qqB", data)
        return cls(seq, ts, bytes(data[17:]))


# ------------------------------------------------------------------------------- internals
def _split_type(typename: str) -> tuple[str, str, str]:
    parts = typename.split("/")
    if len(parts) != 3 or not all(parts) or parts[1] not in ("msg", "srv", "action"):
        raise ValueError(f"a ROS 2 type is written pkg/msg/Type, got {typename!r}")
    return parts[0], parts[1], parts[2]


def check_distro(distro: str) -> None:
    """ValueError naming the formats unless ``distro`` is one of :data:`DISTROS`."""
    if distro not in DISTROS:
        raise ValueError(f"unknown ROS 2 format {distro!r}; expected one of {DISTROS}")


def _check_topic(topic: str) -> None:
    if not topic.startswith("/") or topic.endswith("/") or "//" in topic or len(topic) < 2:
        raise ValueError(f"a fully qualified ROS 2 topic is /a/b, got {topic!r}")
