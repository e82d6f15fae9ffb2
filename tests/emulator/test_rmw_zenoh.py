"""ROS 2 over Zenoh as rmw_zenoh writes it (``radio_emulator/tools/rmw_zenoh.py``): the type hashes
against ROS 2's own generated values, and the keys, tokens, QoS and attachment against the
independent ``zenoh-ros2-sdk`` (pinned in the test extra), which its authors test against a
Jazzy with rmw_zenoh, and against the examples and words of rmw_zenoh's own design document."""

from __future__ import annotations

import pytest
from helpers import ros2_msg_definitions
from hypothesis import given
from hypothesis import strategies as st
from zenoh_ros2_sdk import utils as sdk_utils
from zenoh_ros2_sdk.attachment import Attachment as SdkAttachment
from zenoh_ros2_sdk.entity import EndpointEntity, EntityKind, NodeEntity
from zenoh_ros2_sdk.keyexpr import (
    endpoint_liveliness_keyexpr,
    node_liveliness_keyexpr,
    topic_keyexpr,
)
from zenoh_ros2_sdk.qos import QosDurability, QosHistoryKind, QosProfile, QosReliability

from radio_emulator.tools import rmw_zenoh as rz
from radio_emulator.tools.ros2_messages import TYPES

ROS2_GENERATED_HASHES = {
    # rosidl_generator_c's own output: the type hash a ROS 2 build compiles in, for Kilted
    # (whose definitions of these types are Jazzy's), from micro-ROS builds:
    # github.com/hpmicro/hpm_sdk @ a52d08d1e9d28026c61f497eceb81f53a6786c35,
    # middleware/microros/kilted/include/geometry_msgs/geometry_msgs/msg/detail/
    # pose_array__description.c
    "geometry_msgs/msg/PoseArray": (
        "RIHS01_af0cc36d190e104d546d168d6b39df04fa4b4ccecf59cb4c9ed328d3d5004aa0"
    ),
    # the same, .../diagnostic_msgs/diagnostic_msgs/msg/detail/diagnostic_array__description.c
    "diagnostic_msgs/msg/DiagnosticArray": (
        "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e"
    ),
    # github.com/micro-ROS/micro_ros_arduino @ 42c982c98ad111fb6d052b88fefe6c3d98c8dc94,
    # src/visualization_msgs/msg/detail/marker_array__struct.h (TYPE_HASH)
    "visualization_msgs/msg/MarkerArray": (
        "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf"
    ),
    # a Jazzy workspace's build of robot_localization, which references it:
    # github.com/vincent-tvincent/MQP2025-educational-mobile-robot
    # @ 4e402c5ff6b913a5982aa78682863783602f6330,
    # computer_nodes/build/robot_localization/rosidl_generator_c/robot_localization/srv/detail/
    # set_pose__description.c (EXPECTED_HASH)
    "geometry_msgs/msg/PoseWithCovarianceStamped": (
        "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e"
    ),
    # EXPECTED_HASH of tf2_msgs/msg/TFMessage in the rosidl_generator_c output of an interface
    # package that references it (seen in the public code index, whose record does not name
    # the repository); also checked below by the SDK's own REP-2016 computation
    "tf2_msgs/msg/TFMessage": (
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
    ),
}


def test_every_published_type_has_its_known_hash():
    assert set(ROS2_GENERATED_HASHES) == set(TYPES)
    for typename, expected in ROS2_GENERATED_HASHES.items():
        assert rz.type_hash(typename) == expected
        assert rz.type_hash(typename, "humble") == "TypeHashNotSupported"


@pytest.mark.parametrize("typename", TYPES)
def test_the_sdks_own_hashing_gives_the_same_hash(typename):
    main, *deps = ros2_msg_definitions(typename).items()
    assert sdk_utils.get_type_hash(typename, msg_definition=main[1], dependencies=dict(deps)) == (
        rz.type_hash(typename)
    )


@pytest.mark.parametrize("distro", rz.DISTROS)
def test_data_keys_are_the_sdks(distro):
    for typename in TYPES:
        h = rz.type_hash(typename, distro)
        dds = sdk_utils.ros2_to_dds_type(typename)
        assert rz.dds_type_name(typename) == dds
        for topic in ("/tf", "/robot_3/mates/robot_4"):
            assert rz.topic_key(7, topic, typename, distro) == topic_keyexpr(7, topic, dds, h)
    assert rz.topic_key(0, "/tf", "tf2_msgs/msg/TFMessage") == (
        "0/tf/tf2_msgs::msg::dds_::TFMessage_/"
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
    )


QOS = [
    rz.Qos(),
    rz.Qos(depth=1),
    rz.Qos(reliability=rz.BEST_EFFORT, depth=5),
    rz.Qos(durability=rz.TRANSIENT_LOCAL, depth=1),
    rz.Qos(history=rz.KEEP_ALL),
]


@pytest.mark.parametrize("qos", QOS)
def test_qos_chunks_are_the_sdks(qos):
    theirs = QosProfile(
        reliability=QosReliability(qos.reliability),
        durability=QosDurability(qos.durability),
        history_kind=QosHistoryKind(qos.history),
        history_depth=qos.depth,
    )
    assert qos.encode() == theirs.encode()
    assert rz.Qos().encode() == "::,10:,:,:,,"


@pytest.mark.parametrize(("namespace", "name"), [("/", "rfloc"), ("/lab/team_a", "rfloc_face")])
def test_liveliness_tokens_are_the_sdks(namespace, name):
    node = rz.Node(domain=3, session="a1b2c3d4e5f60718", node_id=0, namespace=namespace, name=name)
    theirs = NodeEntity(3, "a1b2c3d4e5f60718", 0, name, namespace)
    assert node.token() == node_liveliness_keyexpr(theirs)
    typename, topic = "geometry_msgs/msg/PoseArray", "/robot_2/estimate"
    qos = rz.Qos(depth=5)
    endpoint = EndpointEntity(
        theirs,
        12,
        EntityKind.PUBLISHER,
        topic,
        sdk_utils.ros2_to_dds_type(typename),
        rz.type_hash(typename),
        qos.encode(),
    )
    assert node.publisher_token(12, topic, typename, qos) == endpoint_liveliness_keyexpr(endpoint)
    assert node.token().startswith("@ros2_lv/3/a1b2c3d4e5f60718/0/0/NN/%/")


@given(
    st.integers(0, 2**63 - 1),
    st.integers(0, 2**63 - 1),
    st.binary(min_size=rz.GID_SIZE, max_size=rz.GID_SIZE),
)
def test_attachments_are_the_sdks_and_round_trip(seq, ts, gid):
    ours = rz.Attachment(seq, ts, gid)
    data = ours.encode()
    assert data == SdkAttachment(seq, ts, gid).to_bytes()
    assert len(data) == 33 and data[16] == 16  # two int64, the GID's length, the GID
    assert rz.Attachment.decode(data) == ours


# rmw_zenoh's design document, docs/design.md of github.com/ros2/rmw_zenoh
# @ 2feea92b2e423b74ae2a4c0171c56ac851db45af: its examples and its words, taken as they are
DESIGN_CHATTER_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
"""std_msgs/msg/String's hash in the design's examples ("Topic and Service name mapping")."""


def test_keys_are_the_design_documents_examples():
    string = "std_msgs/msg/String"
    assert rz.type_hash(string) == DESIGN_CHATTER_HASH
    assert rz.topic_key(0, "/chatter", string) == (
        f"0/chatter/std_msgs::msg::dds_::String_/{DESIGN_CHATTER_HASH}"
    )
    assert rz.topic_key(0, "/robot1/chatter", string) == (
        f"0/robot1/chatter/std_msgs::msg::dds_::String_/{DESIGN_CHATTER_HASH}"
    )


def test_liveliness_tokens_are_the_design_documents_examples():
    """The section "Graph Cache": the listener node's token, the talker's publisher."""
    listener = rz.Node(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "/", "listener")
    assert listener.token() == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    talker = rz.Node(2, "8b20917502ee955ac4476e0266340d5c", 0, "/", "talker")
    assert talker.publisher_token(10, "/chatter", "std_msgs/msg/String", rz.Qos(depth=7)) == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        f"std_msgs::msg::dds_::String_/{DESIGN_CHATTER_HASH}/::,7:,:,:,,"
    )


def test_the_attachment_is_laid_out_as_the_design_document_says():
    """The section "Publishers": "8 bytes for the sequence number (int64_t), encoded as a
    little-endian; 8 bytes for the timestamp (number of ns since UNIX EPOCH as int64_t),
    encoded as a little-endian; 1 byte for the length of the publisher GID (currently always
    16); 16 bytes for the publisher GID (array of 16 int8_t)"."""
    seq, ts, gid = 0x0102030405060708, 1_766_000_000_123_456_789, bytes(range(0xF0, 0x100))
    expected = (
        seq.to_bytes(8, "little", signed=True)
        + ts.to_bytes(8, "little", signed=True)
        + bytes([16])
        + gid
    )
    assert rz.Attachment(seq, ts, gid).encode() == expected


def test_bad_names_and_attachments_are_refused():
    with pytest.raises(ValueError, match="pkg/msg/Type"):
        rz.dds_type_name("PoseArray")
    with pytest.raises(ValueError, match="fully qualified"):
        rz.topic_key(0, "robot_1/estimate", "geometry_msgs/msg/PoseArray")
    with pytest.raises(ValueError, match="unknown ROS 2 format"):
        rz.type_hash("geometry_msgs/msg/PoseArray", "rolling")
    with pytest.raises(ValueError, match="16 bytes"):
        rz.Attachment(1, 2, b"short").encode()
    with pytest.raises(ValueError, match="an attachment has 33 bytes"):
        rz.Attachment.decode(b"\x00" * 20)
