"""The numba kernels and their plain-Python twins (RFLOC_NO_JIT=1) compute the same estimates."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SAME_AS_COMPILED = 1e-9  # m; rounding differences only

SCRIPT = """
import json, sys
from radio_emulator.world.arena import cyberrescue_arena, generate_trajectory
from radio_emulator.world.spec import RunSpec
from radio_emulator.evaluation.simulation import Simulation
from rfloc_agent.estimator.profiles import AgentConfig
trajectory = generate_trajectory(cyberrescue_arena("F"), 4, 6.0, seed=2)
sim = Simulation(RunSpec(trajectory, 2, 6.0), AgentConfig(profile=sys.argv[1]))
out = []
for k in range(120):
    for e in sim.step(k):
        out.extend(e.pos_m.ravel().tolist() + e.cov_m2.ravel().tolist())
json.dump(out, sys.stdout)
"""


def _run(no_jit: bool, profile: str) -> np.ndarray:
    env = dict(os.environ)
    env.pop("RFLOC_NO_JIT", None)
    if no_jit:
        env["RFLOC_NO_JIT"] = "1"
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, profile],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=Path(__file__).resolve().parents[1],
        check=True,
    )
    return np.array(json.loads(done.stdout), dtype=float)


@pytest.mark.parametrize("profile", ["paper", "improved"])
def test_plain_python_kernels_match_compiled(profile):
    compiled, plain = _run(False, profile), _run(True, profile)
    assert compiled.shape == plain.shape and compiled.size > 0
    np.testing.assert_allclose(plain, compiled, rtol=0, atol=SAME_AS_COMPILED)


def test_a_process_that_must_compile_says_so_and_one_that_loads_says_nothing(tmp_path, monkeypatch):
    from rfloc_agent.estimator import jit

    monkeypatch.setattr(jit, "kernel_backend", lambda: "numba")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    notice = jit.compile_notice()
    assert notice is not None and "about 30 s" in notice and "rfloc kernels build" in notice
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "smacof.stress_kernel-32.py311.nbi").write_bytes(b"")
    assert jit.compile_notice() is None  # numba's cache of these sources: it only loads
    monkeypatch.setattr(jit, "kernel_backend", lambda: "native")
    (tmp_path / "sub" / "smacof.stress_kernel-32.py311.nbi").unlink()
    assert jit.compile_notice() is None
