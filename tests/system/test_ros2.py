"""``rfloc ros2`` during a lockstep run, seen by an independent ROS 2-over-Zenoh implementation
(``zenoh-ros2-sdk``, pinned in the test extra; its authors test it against a Jazzy with
rmw_zenoh): it subscribes to each topic by its ROS 2 name and type (computing the type hashes
itself, from the message definitions), decodes every message, and its topic discovery lists
rfloc's node and topics (docs/design.md §6.3)."""

from __future__ import annotations

import itertools
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
import zenoh
from helpers import ros2_msg_definitions
from reference import ROBOTS, assert_same_estimates, in_process
from teams import PROCESS_TIMEOUT_S, WAIT_S, running_team, unique_prefix, wait_for

from radio_emulator.tools import rmw_zenoh as rz
from radio_emulator.tools.harness import EmulatorOptions, free_port
from radio_emulator.tools.ros2_cli import ANNOUNCED, READY
from radio_emulator.tools.ros2_face import ELLIPSES_EVERY_S
from radio_emulator.tools.ros2_messages import (
    MARKER_ARRAY,
    POSE_ARRAY,
    POSE_WITH_COVARIANCE,
    TF_MESSAGE,
    TYPES,
)
from rfloc_agent.net import security
from rfloc_agent.wire import protocol
from rfloc_agent.wire.tdma import SLOT_S

sdk = pytest.importorskip("zenoh_ros2_sdk")  # in the test extra: always there in CI
from zenoh_ros2_sdk import message_registry  # noqa: E402
from zenoh_ros2_sdk.discovery import get_topic_info, get_topic_names_and_types  # noqa: E402
from zenoh_ros2_sdk.session import ZenohSession  # noqa: E402
from zenoh_ros2_sdk.subscriber import ROS2Subscriber  # noqa: E402

DOMAIN = 7
SAME = 1e-9
"""The agents' numbers as ROS 2 receives them [m, m²] (the issue's tolerance)."""


def write_message_definitions(folder: Path) -> Path:
    """The .msg files of every type rfloc publishes and of the types they use, from the Jazzy
    definitions (rosbags' store), where the SDK looks for them: it parses them and computes
    the type hashes itself, and needs no network to fetch them."""
    for typename in TYPES:
        files = ros2_msg_definitions(typename)
        for name, body in files.items():
            package, kind, leaf = name.split("/")
            path = folder / package / kind / f"{leaf}.msg"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(body)
    return folder


def test_an_independent_ros2_implementation_sees_the_team(tmp_path):
    duration, seed = 12.0, 6
    slots = round(duration / SLOT_S)
    message_registry._registry = None
    message_registry.get_registry(str(write_message_definitions(tmp_path / "msg")))
    received: dict[str, list] = defaultdict(list)
    lock = threading.Lock()

    def keep(topic):
        def on_message(msg):
            with lock:
                received[topic].append(msg)

        return on_message

    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=seed)
    subscribers = []
    host, port = "127.0.0.1", free_port()
    ros2_router = zenoh.open(router_config(f"tcp/{host}:{port}"))  # the ROS 2 side's router
    with (
        ros2_router,
        running_team(tmp_path / "run", emulator, ROBOTS, start_agents=False) as (
            team,
            heard,
        ),
    ):
        log = tmp_path / "ros2.log"
        with log.open("w") as out:
            face = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "radio_emulator.tools.ros2_cli",
                    "--connect",
                    team.endpoint,
                    "--prefix",
                    team.prefix,
                    "--domain-id",
                    str(DOMAIN),
                    "--ros2-connect",
                    f"tcp/{host}:{port}",
                    "--exit-at-end",
                ],
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        try:
            wait_for(lambda: READY in log.read_text(), "the ROS 2 face")
            topics = {f"/robot_{r}/estimate": POSE_ARRAY for r in ROBOTS}
            topics |= {f"/robot_1/mates/robot_{r}": POSE_WITH_COVARIANCE for r in ROBOTS[1:]}
            topics |= {"/robot_1/ellipses": MARKER_ARRAY, "/tf": TF_MESSAGE, "/truth": POSE_ARRAY}
            for topic, typename in topics.items():
                subscribers.append(
                    ROS2Subscriber(
                        topic,
                        typename,
                        keep(topic),
                        domain_id=DOMAIN,
                        router_ip=host,
                        router_port=int(port),
                    )
                )
            # the run's description names the team: every topic is announced before slot 0;
            # ros2 topic list -t and ros2 topic info, by the SDK's own discovery
            wait_for(lambda: ANNOUNCED in log.read_text(), "the face's topics")
            listed = dict(get_topic_names_and_types(DOMAIN, host, int(port), timeout=2.0))
            infos = {
                t: get_topic_info(t, DOMAIN, host, int(port), timeout=1.0, verbose=True)
                for t in topics
            }
            team.start_agents()
            done = team.wait(PROCESS_TIMEOUT_S)
            assert face.wait(WAIT_S) == 0, log.read_text()  # it publishes all it heard first
            time.sleep(1.0)  # the last samples reach the subscribers
        finally:
            for sub in subscribers:
                sub.close()
            if face.poll() is None:
                face.kill()
                face.wait(WAIT_S)
            ZenohSession.get_instance().close()
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    for topic, typename in topics.items():
        assert typename in listed.get(topic, []), (topic, listed.get(topic))
        publishers = infos[topic].publishers
        assert [(p.node_name, p.topic_type) for p in publishers] == [("rfloc", typename)], topic
        assert publishers[0].type_hash == rz.type_hash(typename)
    # every slot and robot: the poses and covariances are the agents' estimates
    placed = {k: e for k, e in heard.estimates.items() if len(e.ids) >= 2}
    for rid in ROBOTS:
        got = {_slot(m.header): m for m in received[f"/robot_{rid}/estimate"]}
        mine = {slot: e for (src, slot), e in placed.items() if src == rid}
        assert set(got) == set(mine) and mine, rid
        for slot, est in mine.items():
            xy = np.array([[p.position.x, p.position.y] for p in got[slot].poses])
            np.testing.assert_allclose(xy, est.pos_m, atol=SAME, rtol=0)
    for rid in ROBOTS[1:]:
        for msg in received[f"/robot_1/mates/robot_{rid}"]:
            est = placed[(1, _slot(msg.header))]
            k = est.ids.index(rid)
            cov = np.asarray(msg.pose.covariance).reshape(6, 6)
            np.testing.assert_allclose(cov[:2, :2], est.cov_m2[k], atol=SAME, rtol=0)
            assert msg.pose.pose.position.y == pytest.approx(est.pos_m[k][1], abs=SAME)
    # the truth of every slot; /tf and the ellipses present
    assert sorted(_slot(m.header) for m in received["/truth"]) == list(range(slots))
    assert received["/tf"] and all(
        m.transforms[0].header.frame_id == "world" for m in received["/tf"]
    )
    stamps = [_slot(m.markers[0].header) for m in received["/robot_1/ellipses"]]
    every = round(ELLIPSES_EVERY_S / SLOT_S)
    assert stamps and all(b - a >= every for a, b in itertools.pairwise(stamps))
    assert len(stamps) >= len(received["/robot_1/estimate"]) // every
    # the lockstep run with the ROS 2 face attached is the simulator's
    assert_same_estimates(heard.estimates, in_process(duration, seed), slots)


def test_under_mtls_the_face_hears_with_its_own_certificate_and_puts_only_on_the_ros2_side(
    tmp_path,
):
    """A team under mutual TLS and access control: the face, with the ``ros2`` certificate
    made by ``rfloc certs``, hears the team and puts every sample on the ROS 2 side's router
    (plain TCP on loopback here); the team's router denies it nothing, since it put nothing
    there, and the run is the simulator's."""
    certs = tmp_path / "certs"
    keys = protocol.Keys(unique_prefix())
    security.create_team_certificates(certs, ROBOTS, ["127.0.0.1"], keys)
    duration, seed = 6.0, 4
    slots = round(duration / SLOT_S)
    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=seed, tls_dir=certs)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    counts: Counter = Counter()
    lock = threading.Lock()

    def on_sample(sample) -> None:
        topic = str(sample.key_expr).split("/")[1:-2]  # <domain>/<topic>/<type>/<hash>
        with lock:
            counts["/" + "/".join(topic)] += 1

    ros2_router = zenoh.open(router_config(endpoint))
    sub = ros2_router.declare_subscriber(f"{DOMAIN}/**", on_sample)
    try:
        with running_team(
            tmp_path / "run", emulator, ROBOTS, prefix=keys.prefix, start_agents=False
        ) as (team, heard):
            assert team.endpoint.startswith("tls/")
            team.start_ros2(endpoint, DOMAIN)  # with the emulator's tls_dir: its certificate
            team.start_agents()
            done = team.wait(PROCESS_TIMEOUT_S)
        time.sleep(0.5)  # the last samples reach the subscriber
    finally:
        sub.undeclare()
        ros2_router.close()
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    assert "ros2" in done.exit_codes
    assert counts["/truth"] == slots
    placed = [e for e in heard.estimates.values() if len(e.ids) >= 2]
    for rid in ROBOTS:
        assert counts[f"/robot_{rid}/estimate"] == sum(e.src == rid for e in placed), rid
    assert counts["/tf"] > 0 and counts["/robot_1/ellipses"] > 0
    denials = done.emulator_stats["acl_denials"]
    assert not [d for d in denials if d.startswith("ros2")], denials
    assert_same_estimates(heard.estimates, in_process(duration, seed), slots)


def router_config(endpoint: str):
    """A plain Zenoh router on a loopback endpoint, no scouting: the ROS 2 side."""
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", f'["{endpoint}"]')
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def _slot(header) -> int:
    return round((header.stamp.sec + header.stamp.nanosec * 1e-9) / SLOT_S)
