"""The multi-host path: every agent in its own network namespace with its own address on a
bridge, the emulator in another, explicit unicast endpoints (deploy/netns-lan.sh); over plain
TCP and under mutual TLS with access control (the team's certificates name the emulator's
address on the bridge).

Needs root and iproute2; skipped with the reason otherwise. The namespaces are removed in a
``finally`` block, and every process started is stopped by its PID (the harness).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import time
import uuid
from collections.abc import Iterator

import numpy as np
import pytest
from reference import ROBOTS, SAME
from teams import PROCESS_TIMEOUT_S, ROOT, prepare

from radio_emulator.evaluation.results_io import load_run
from radio_emulator.evaluation.simulation import run
from radio_emulator.tools.harness import EMULATOR, AgentOptions, EmulatorOptions, Team, agent_name
from radio_emulator.world.scenarios import build_runs
from rfloc_agent.net.security import create_team_certificates
from rfloc_agent.wire.protocol import Keys

SCRIPT = ROOT / "deploy" / "netns-lan.sh"
DURATION_S = 20.0
SEED = 2
SUBNET = "10.77.9"


def _namespaces_available() -> str | None:
    if os.geteuid() != 0:
        return "needs root to create network namespaces"
    if shutil.which("ip") is None:
        return "needs iproute2 (the ip command)"
    probe = f"rfprobe{uuid.uuid4().hex[:6]}"
    done = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if done.returncode != 0:
        return f"cannot create network namespaces here: {done.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], check=False)
    return None


REASON = _namespaces_available()


@contextlib.contextmanager
def namespaced_lan() -> Iterator[tuple[dict[str, str], str]]:
    """A namespace per process on one bridge (``netns-lan.sh up``), removed afterwards in every
    path; yields the namespace of each process name and the emulator's address."""
    prefix = f"rf{uuid.uuid4().hex[:4]}"
    env = dict(os.environ, RFLOC_NETNS_PREFIX=prefix, RFLOC_NETNS_SUBNET=SUBNET)
    prepare()
    namespaces = {EMULATOR: f"{prefix}-emu"}
    namespaces.update({agent_name(rid): f"{prefix}-r{rid}" for rid in ROBOTS})
    try:
        subprocess.run(
            ["bash", str(SCRIPT), "up", str(len(ROBOTS))],
            env=env,
            check=True,
            capture_output=True,
            timeout=60,
        )
        yield namespaces, f"{SUBNET}.1"
    finally:
        subprocess.run(
            ["bash", str(SCRIPT), "down"], env=env, check=False, capture_output=True, timeout=60
        )


@pytest.mark.skipif(REASON is not None, reason=REASON or "")
@pytest.mark.parametrize("secure", [False, True], ids=["tcp", "mtls-acl"])
def test_agents_in_their_own_namespaces_reproduce_the_in_process_run(tmp_path, secure):
    certs = None
    if secure:
        certs = tmp_path / "certs"
        create_team_certificates(certs, ROBOTS, [f"{SUBNET}.1"], Keys())
    emulator = EmulatorOptions(scenario="paper", duration_s=DURATION_S, seed=SEED, tls_dir=certs)
    agents = [AgentOptions(rid, seed=SEED, tls_dir=certs) for rid in ROBOTS]
    with namespaced_lan() as (namespaces, address):
        endpoint = f"{'tls' if secure else 'tcp'}/{address}:7447"
        with Team(
            tmp_path, emulator, agents, endpoint=endpoint, namespaces=namespaces, cwd=ROOT
        ) as team:
            done = team.wait(PROCESS_TIMEOUT_S)
    assert set(done.exit_codes.values()) == {0}, (done.exit_codes, team.emulator.log.read_text())
    spec = build_runs("paper", 1, DURATION_S, SEED)[0]
    lan = load_run(done.samples, spec).samples
    ref = run(spec).samples

    def by_key(s):
        order = np.lexsort((s.target, s.agent, s.slot))
        return (
            np.stack([s.slot, s.agent, s.target])[:, order],
            s.error_m[order],
            s.mahalanobis2[order],
        )

    (k1, e1, m1), (k2, e2, m2) = by_key(lan), by_key(ref)
    np.testing.assert_array_equal(k1, k2)
    np.testing.assert_allclose(e1, e2, rtol=0, atol=SAME)
    np.testing.assert_allclose(m1, m2, rtol=1e-9)


LINK_DOWN_S = 15.0
REALTIME_S = 45.0
DOWN_AT_S = 12.0
"""When robot 3's link goes down, after the emulator has started [s] (the team joins first)."""
ONE_SLOT_MS = 50.0
BACK_WITHIN_S = 2.0


@pytest.mark.skipif(REASON is not None, reason=REASON or "")
def test_one_robots_link_down_holds_up_no_one_else_in_realtime(tmp_path):
    """Robot 3's interface down for 15 s in its namespace, in realtime: the other robots'
    estimate latency p99 stays under one slot, and robot 3 estimates again within 2 s of its
    link coming back."""
    lease = ("--lease-s", "3")  # the LAN guide's lease
    emulator = EmulatorOptions(
        scenario="paper", duration_s=REALTIME_S, seed=SEED, mode="realtime", extra=lease
    )
    agents = [AgentOptions(rid, seed=SEED, range_timeout_s=0.03, extra=lease) for rid in ROBOTS]
    with namespaced_lan() as (namespaces, address):
        link = ["ip", "-n", namespaces[agent_name(3)], "link", "set", "eth0"]
        with Team(
            tmp_path,
            emulator,
            agents,
            endpoint=f"tcp/{address}:7447",
            namespaces=namespaces,
            cwd=ROOT,
        ) as team:
            time.sleep(DOWN_AT_S)
            assert team.emulator.poll() is None
            subprocess.run([*link, "down"], check=True, timeout=10)
            down = time.time()
            time.sleep(LINK_DOWN_S)
            subprocess.run([*link, "up"], check=True, timeout=10)
            up = time.time()
            done = team.wait(PROCESS_TIMEOUT_S)
    assert set(done.exit_codes.values()) == {0}, (done.exit_codes, team.emulator.log.read_text())
    s = done.emulator_stats
    t0 = s["first_clock_unix"]
    assert t0 < down, "the link went down before the run began"
    for rid in (1, 2, 4, 5):
        assert s["latency"][str(rid)]["p99_ms"] < ONE_SLOT_MS, (rid, s["latency"][str(rid)])
    spec = build_runs("paper", 1, REALTIME_S, SEED)[0]
    samples = load_run(done.samples, spec).samples
    up_slot = (up - t0) / spec.slot_s
    down_slot = (down - t0) / spec.slot_s
    mine = np.unique(samples.slot[samples.agent == 3])
    assert mine.size and mine.min() < down_slot  # robot 3 estimated before
    after = mine[mine > up_slot]
    assert after.size, "robot 3 never estimated again"
    back_s = (after.min() - up_slot) * spec.slot_s
    assert back_s <= BACK_WITHIN_S, back_s
