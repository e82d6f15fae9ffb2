"""The multi-host path: every agent in its own network namespace with its own address on a
bridge, the emulator in another, explicit unicast endpoints (deploy/netns-lan.sh).

Needs root and iproute2; skipped with the reason otherwise. The namespaces are removed in a
``finally`` block, and every process started is stopped by its PID.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid

import numpy as np
import pytest
from multiproc import ROOT, prepare, stop_all

from radio_emulator.results_io import load_run
from radio_emulator.scenarios import build_runs
from radio_emulator.simulation import run

SCRIPT = ROOT / "deploy" / "netns-lan.sh"
SAME = 1e-9
DURATION_S = 20.0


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


@pytest.mark.skipif(REASON is not None, reason=REASON or "")
def test_agents_in_their_own_namespaces_reproduce_the_in_process_run(tmp_path):
    prefix = f"rf{uuid.uuid4().hex[:4]}"
    env = dict(os.environ, RFLOC_NETNS_PREFIX=prefix, RFLOC_NETNS_SUBNET="10.77.9")
    robots = [1, 2, 3, 4, 5]
    procs: list[subprocess.Popen] = []
    logs = []
    prepare()
    try:
        subprocess.run(
            ["bash", str(SCRIPT), "up", str(len(robots))],
            env=env,
            check=True,
            capture_output=True,
            timeout=60,
        )
        endpoint = "tcp/10.77.9.1:7447"
        samples = tmp_path / "run.npz"

        def start(ns: str, args: list[str], name: str) -> subprocess.Popen:
            log = (tmp_path / f"{name}.log").open("w")
            logs.append(log)
            return subprocess.Popen(
                ["ip", "netns", "exec", ns, sys.executable, "-m", *args],
                cwd=ROOT,
                stdout=log,
                stderr=subprocess.STDOUT,
            )

        procs.append(
            start(
                f"{prefix}-emu",
                [
                    "radio_emulator.emulator_cli",
                    "--scenario",
                    "paper",
                    "--duration",
                    str(DURATION_S),
                    "--seed",
                    "2",
                    "--listen",
                    endpoint,
                    "--samples-out",
                    str(samples),
                    "--no-progress",
                    "--log-level",
                    "warning",
                ],
                "emulator",
            )
        )
        for rid in robots:
            procs.append(
                start(
                    f"{prefix}-r{rid}",
                    [
                        "rfloc_agent.cli",
                        "--robot-id",
                        str(rid),
                        "--seed",
                        "2",
                        "--connect",
                        endpoint,
                        "--log-level",
                        "warning",
                    ],
                    f"agent{rid}",
                )
            )
        assert procs[0].wait(timeout=240) == 0, (tmp_path / "emulator.log").read_text()
        for p in procs[1:]:
            assert p.wait(timeout=30) == 0
    finally:
        stop_all(procs)
        for log in logs:
            log.close()
        subprocess.run(
            ["bash", str(SCRIPT), "down"], env=env, check=False, capture_output=True, timeout=60
        )
    spec = build_runs("paper", 1, DURATION_S, 2)[0]
    lan = load_run(samples, spec).samples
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
