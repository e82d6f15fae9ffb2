"""``rfloc-view`` with a real WebSocket client (Foxglove's protocol, ``foxglove.sdk.v1``) during
a lockstep run: the channels and schemas it advertises, every slot's truth scene and every
placed estimate's scene received, and the run with the viewer and a recorder attached is the
simulator's (docs/design.md §6.2)."""

from __future__ import annotations

import json
import re
import struct
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict

from reference import ROBOTS, assert_same_estimates, in_process
from teams import PROCESS_TIMEOUT_S, WAIT_S, running_team, wait_for
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from radio_emulator.tools.harness import EmulatorOptions
from radio_emulator.tools.recording import read_recording
from radio_emulator.tools.view_cli import READY
from rfloc_agent.wire.tdma import SLOT_S

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


class FoxgloveClient:
    """Subscribes to every channel the server advertises; counts messages and log times."""

    def __init__(self, url: str) -> None:
        self._connection = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=WAIT_S)
        self.ws = self._connection.__enter__()
        self.channels: dict[int, dict] = {}
        self.log_times: dict[str, list[int]] = defaultdict(list)
        self._subscriptions: dict[int, str] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while True:
                frame = self.ws.recv()
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    with self._lock:
                        self.log_times[self._subscriptions[sub]].append(log_time)
        except (ConnectionClosed, OSError):
            return

    def _on_text(self, message: dict) -> None:
        if message.get("op") != "advertise":
            return
        subscribe = []
        with self._lock:
            for ch in message["channels"]:
                self.channels[ch["id"]] = ch
                self._subscriptions[ch["id"]] = ch["topic"]
                subscribe.append({"id": ch["id"], "channelId": ch["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscribe}))

    def topics(self) -> dict[str, dict]:
        with self._lock:
            return {ch["topic"]: ch for ch in self.channels.values()}

    def close(self) -> None:
        self._connection.__exit__(None, None, None)
        self._thread.join(WAIT_S)


def test_a_live_view_serves_every_slot_and_changes_nothing(tmp_path):
    duration, seed = 30.0, 6
    slots = round(duration / SLOT_S)
    expected = {"/truth", "/tf", "/rfloc/figures", *(f"/robot_{r}/estimate" for r in ROBOTS)}
    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=seed)
    with running_team(tmp_path / "run", emulator, ROBOTS, start_agents=False) as (team, heard):
        log = tmp_path / "view.log"
        with log.open("w") as out:
            viewer = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "radio_emulator.tools.view_cli",
                    "--connect",
                    team.endpoint,
                    "--prefix",
                    team.prefix,
                    "--port",
                    "0",
                    "--exit-at-end",
                ],
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        ws = None
        try:
            wait_for(lambda: READY in log.read_text(), "the viewer")
            port = int(re.search(r"ws://127\.0\.0\.1:(\d+)", log.read_text())[1])
            ws = FoxgloveClient(f"ws://127.0.0.1:{port}")
            # the run's description gives the team: every channel is advertised before slot 0
            wait_for(lambda: expected <= set(ws.topics()), "the viewer's channels")
            time.sleep(0.5)  # the subscription reaches the server
            team.start_recorder(tmp_path / "run.mcap")  # a recorder attached too
            team.start_agents()
            done = team.wait(PROCESS_TIMEOUT_S)
            assert viewer.wait(WAIT_S) == 0
            topics = ws.topics()
        finally:
            if ws is not None:
                ws.close()
            if viewer.poll() is None:
                viewer.kill()
                viewer.wait(WAIT_S)
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    # the advertised channels and their schemas
    assert expected <= set(topics), topics.keys()
    for topic in ("/truth", *(f"/robot_{r}/estimate" for r in ROBOTS)):
        assert topics[topic]["schemaName"] == "foxglove.SceneUpdate", topics[topic]
        assert topics[topic]["encoding"] == "protobuf"
    assert topics["/tf"]["schemaName"] == "foxglove.FrameTransforms"
    assert topics["/rfloc/figures"]["encoding"] == "json"
    # every slot's truth scene, at the slot's virtual time
    truth_times = sorted(ws.log_times["/truth"])
    assert truth_times == [round(k * SLOT_S * 1e9) for k in range(slots)]
    # every placed estimate's scene (robots alone have none)
    placed = Counter(r for (r, _), e in heard.estimates.items() if len(e.ids) >= 2)
    for rid in ROBOTS:
        assert len(ws.log_times[f"/robot_{rid}/estimate"]) == placed[rid] > 0, rid
    assert len(ws.log_times["/tf"]) == sum(placed.values())
    # the run with the viewer and a recorder attached is the simulator's, and so is the recording
    reference = in_process(duration, seed)
    assert_same_estimates(heard.estimates, reference, slots)
    recorded = read_recording(tmp_path / "run.mcap").estimates
    assert_same_estimates({(e.src, e.slot): e for e in recorded}, reference, slots)
