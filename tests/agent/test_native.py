"""The native kernel module (``rfloc-kernels build``): the same estimates as numba's, without
numba in the process, every argument checked, and never a module built for other sources."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_jit import SAME_AS_COMPILED, SCRIPT

from radio_emulator.tools import kernels_cli
from rfloc_agent.estimator import jit

ROOT = Path(__file__).resolve().parents[2]
CHILD_TIMEOUT_S = 300


@pytest.fixture(scope="module")
def kernel_dir() -> Path:
    """The native module built for this checkout where users' processes find it (the test
    session builds it before it starts, as the launcher does: ``tests/conftest.py``)."""
    built = kernels_cli.build()
    assert built.is_file() and built == jit.native_module_path()
    assert jit.native_manifest_path().is_file()
    return built.parent


def _python(code: str, kernel_dir: Path, *args: str, native: str = "1") -> str:
    env = dict(os.environ, RFLOC_KERNEL_DIR=str(kernel_dir), RFLOC_NATIVE=native)
    env.pop("RFLOC_NO_JIT", None)
    done = subprocess.run(
        [sys.executable, "-c", code, *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=CHILD_TIMEOUT_S,
        cwd=ROOT,
        check=True,
    )
    return done.stdout


BACKEND = (
    "import sys, rfloc_agent.estimator.jit as j; print(j.kernel_backend(), 'numba' in sys.modules)"
)


@pytest.mark.parametrize("profile", ["paper", "improved"])
def test_native_kernels_give_numbas_estimates_without_numba(kernel_dir, profile):
    native = _python(SCRIPT + "\nprint()\n" + BACKEND, kernel_dir, profile)
    compiled = _python(SCRIPT + "\nprint()\n" + BACKEND, kernel_dir, profile, native="0")
    native_estimates, native_backend = native.strip().split("\n")
    compiled_estimates, compiled_backend = compiled.strip().split("\n")
    assert native_backend == "native False"
    assert compiled_backend == "numba True"
    a, b = np.array(json.loads(native_estimates)), np.array(json.loads(compiled_estimates))
    assert a.shape == b.shape and a.size > 0
    np.testing.assert_allclose(a, b, rtol=0, atol=SAME_AS_COMPILED)


WRONG_ARGUMENTS = """
import numpy as np
from rfloc_agent.estimator import alignment, jit, keyed_random, smacof
assert jit.kernel_backend() == "native"
G = np.ones((4, 4)); w = np.ones((4, 4)); X = np.ones((4, 2)); D = np.empty((4, 4))
print(smacof.stress_kernel(G, w, X, D))
for args in [(G.astype(np.int64), w, X, D), (G.ravel(), w, X, D),
             (np.asfortranarray(G[:, :3]), w, X, D), (G, w, X), ([[1.0]], w, X, D)]:
    try:
        smacof.stress_kernel(*args)
        print("accepted")
    except TypeError as error:
        print("TypeError", "stress_kernel" in str(error))
try:
    keyed_random._stream_id_kernel((1, 2, 3, 4, 5, 6, 7, 8, 9))
except TypeError as error:
    print("TypeError", "tuple of 9" in str(error))
# a default argument is passed for the caller
P = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]); R = P @ np.array([[0.0, -1.0], [1.0, 0.0]])
use = np.ones(3, dtype=bool); out1 = np.empty((3, 2)); out2 = np.empty((3, 2))
m1 = alignment.align_about_self_kernel(P, R, use, 0, out1)
m2 = alignment.align_about_self_kernel(P, R, use, 0, out2, True)
print(m1 == m2, np.array_equal(out1, out2), np.allclose(out1, R))
"""


GIL_PROBE = """
import sys, threading, time
import numpy as np
from rfloc_agent.estimator import jit, smacof
m = 5000
G = np.ones((m, m)); w = np.ones((m, m)); X = np.random.default_rng(1).random((m, 2))
D = np.empty((m, m))
smacof.stress_kernel(G[:3, :3].copy(), w[:3, :3].copy(), X[:3].copy(), D[:3, :3].copy())
done = threading.Event()
def work():
    time.sleep(0.05)  # the main thread is in its loop by then
    t0 = time.perf_counter()
    smacof.stress_kernel(G, w, X, D)
    print("call_ms", (time.perf_counter() - t0) * 1e3)
    done.set()
worker = threading.Thread(target=work)
sys.setswitchinterval(1e-4)
last = time.perf_counter(); gap = 0.0; worker.start()
while not done.is_set():
    now = time.perf_counter(); gap = max(gap, now - last); last = now
print("longest_pause_ms", gap * 1e3)
print("backend", jit.kernel_backend())
worker.join()
"""
GIL_PAUSE_FRACTION = 0.5
"""Longest pause of the main thread's loop while a kernel runs in another, as a fraction of the
kernel's call: a kernel that held the GIL would pause it for the whole call (measured: 80 of
85 ms), one that releases it for a few scheduler ticks (measured: 5 of 250 ms)."""


@pytest.mark.parametrize("native", ["1", "0"])
def test_a_kernel_lets_other_threads_run_while_it_computes(kernel_dir, native):
    """Kernels are compiled ``nogil`` (``radio_emulator/tools/aot.py`` for the native module):
    while one runs, the process's other threads (Zenoh's callbacks) go on."""
    found = dict(
        line.split() for line in _python(GIL_PROBE, kernel_dir, native=native).split("\n") if line
    )
    assert found["backend"] == ("native" if native == "1" else "numba")
    assert float(found["call_ms"]) > 20, "the probe's call is too short to tell"
    assert float(found["longest_pause_ms"]) < GIL_PAUSE_FRACTION * float(found["call_ms"]), found


def test_native_kernels_refuse_arguments_of_other_types(kernel_dir):
    lines = _python(WRONG_ARGUMENTS, kernel_dir).strip().split("\n")
    assert lines[0] == "6.0"
    assert lines[1:6] == ["TypeError True"] * 5
    assert lines[6] == "TypeError True"
    assert lines[7] == "True True True"


def test_the_native_module_is_ignored_when_asked(kernel_dir):
    assert _python(BACKEND, kernel_dir, native="0").split() == ["numba", "True"]


def test_a_module_built_for_other_sources_is_never_loaded(tmp_path, monkeypatch):
    package = tmp_path / "rfloc_agent"
    shutil.copytree(jit.PACKAGE_ROOT, package, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(jit, "PACKAGE_ROOT", package)
    before = jit.native_module_name()
    assert before == jit.native_module_name()
    source = package / "estimator" / "smacof.py"
    source.write_text(source.read_text() + "\n# an edit\n")
    after = jit.native_module_name()
    assert after != before and after.startswith("rfloc_kernels_")


ADAPTERS = (
    "runtime.py",
    "session/agent.py",
    "session/slots.py",
    "wire/protocol.py",
    "net/transport.py",
    "cli.py",
    "net/security.py",
)
"""Modules that neither define nor call kernels: an edit there keeps the native module."""


def test_the_module_name_follows_the_kernels_sources_and_not_the_adapters(tmp_path, monkeypatch):
    package = tmp_path / "rfloc_agent"
    shutil.copytree(jit.PACKAGE_ROOT, package, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(jit, "PACKAGE_ROOT", package)
    names = {path.relative_to(package).as_posix() for path in jit.kernel_sources()}
    defining = {
        p.relative_to(package).as_posix() for p in package.rglob("*.py") if "@njit" in p.read_text()
    }
    assert defining and defining <= names
    # ranging.py defines kernels, core.py calls them
    assert {"estimator/jit.py", "estimator/ranging.py", "estimator/core.py"} <= names
    assert names.isdisjoint(ADAPTERS)

    def edited(name: str) -> str:
        source = package / name
        source.write_text(source.read_text() + "\n# an edit\n")
        return jit.native_module_name()

    before = jit.native_module_name()
    for adapter in ADAPTERS:
        assert edited(adapter) == before, adapter
    assert edited("estimator/ranging.py") != before
    after_config = jit.native_module_name()
    assert edited("estimator/core.py") != after_config


def test_numba_caches_the_kernels_of_each_version_of_the_sources_apart(tmp_path):
    # numba invalidates a kernel's cache when its own file changes, not when a kernel it calls
    # in another file does: the cache is named after all the kernels' sources instead
    code = (
        "import numba, rfloc_agent.estimator.jit as j\n"
        "print(numba.config.CACHE_DIR)\n"
        "print(j.numba_caches() / j.native_module_name())\n"
    )
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path), RFLOC_NATIVE="0")
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("RFLOC_NO_JIT", None)
    run = dict(capture_output=True, text=True, timeout=CHILD_TIMEOUT_S, cwd=ROOT, check=True)
    used, expected = subprocess.run([sys.executable, "-c", code], env=env, **run).stdout.split()
    assert used == expected
    assert Path(used).parent == tmp_path / "rfloc" / "numba"
    assert Path(used).name.startswith("rfloc_kernels_")
    # the user's own choice wins
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    used, _ = subprocess.run([sys.executable, "-c", code], env=env, **run).stdout.split()
    assert used == str(tmp_path / "mine")


def test_clean_removes_only_modules_of_other_sources(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RFLOC_KERNEL_DIR", str(tmp_path))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    current_cache = jit.numba_cache_dir()
    stale_cache = current_cache.parent / "rfloc_kernels_0123456789abcdef"
    for folder in (current_cache, stale_cache):
        folder.mkdir(parents=True)
        (folder / "smacof.smacof_kernel-50.py311.nbi").write_text("")
    current = jit.native_module_path()
    current.write_bytes(b"")
    jit.native_manifest_path().write_text("{}")
    stale = [tmp_path / "rfloc_kernels_0123456789abcdef.json", tmp_path / "rfloc_kernels_00.so"]
    for path in stale:
        path.write_text("")
    other = tmp_path / "notes.txt"
    other.write_text("kept")
    assert kernels_cli.main(["clean"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [current.name, jit.native_manifest_path().name, other.name, "cache"]
    )
    out = capsys.readouterr().out
    assert all(f"removed {path}" in out for path in stale)
    assert f"removed {stale_cache}" in out
    assert not stale_cache.exists() and current_cache.is_dir()


def test_status_says_which_backend_a_process_would_use(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RFLOC_KERNEL_DIR", str(tmp_path))
    monkeypatch.delenv("RFLOC_NATIVE", raising=False)
    monkeypatch.delenv("RFLOC_NO_JIT", raising=False)
    assert kernels_cli.main(["status"]) == 0
    out = capsys.readouterr().out
    assert "backend of a process started now: numba" in out and "(not built)" in out


FAKE_CHILD = """
import importlib.machinery, sys
from pathlib import Path
scratch, name = Path(sys.argv[2]), sys.argv[3]
print("stage: tracing the paper profile on 3 robots", flush=True)
print("paper__a_kernel (float64,)")
print("stage: compiling 1 kernel signatures ahead of time", flush=True)
(scratch / (name + importlib.machinery.EXTENSION_SUFFIXES[0])).write_bytes(b"")
(scratch / (name + ".json")).write_text("{}")
"""


def test_a_build_shows_each_stage_as_it_starts(tmp_path, monkeypatch):
    (tmp_path / "fake_kernel_child.py").write_text(FAKE_CHILD)
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    monkeypatch.setenv("RFLOC_KERNEL_DIR", str(tmp_path / "kernels"))
    monkeypatch.setattr(kernels_cli, "CHILD_MODULE", "fake_kernel_child")
    stages: list[str] = []
    built = kernels_cli.build(progress=stages.append)
    assert built == jit.native_module_path() and built.is_file()
    assert [s.rsplit(" (", 1)[0] for s in stages] == [
        "tracing the paper profile on 3 robots",
        "compiling 1 kernel signatures ahead of time",
    ]
    assert all(s.endswith(" s)") for s in stages)
    assert kernels_cli.build(progress=stages.append) == built and len(stages) == 2  # up to date


def test_a_failed_build_says_what_it_needs(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RFLOC_KERNEL_DIR", str(tmp_path))
    monkeypatch.setattr(kernels_cli, "CHILD_MODULE", "radio_emulator.no_such_module")
    assert kernels_cli.main(["build"]) == 1
    err = capsys.readouterr().err
    assert "building the native kernels failed" in err and "C compiler" in err
    assert not jit.native_module_path().exists()


def test_a_broken_module_falls_back_to_numba_with_a_warning(tmp_path):
    code = (
        "import warnings, sys\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        "    warnings.simplefilter('always')\n"
        "    import rfloc_agent.estimator.jit as j\n"
        "print(j.kernel_backend(), any('cannot load the native kernels' in str(w.message)"
        " for w in caught))\n"
    )
    paths = (
        "import rfloc_agent.estimator.jit as j; "
        "print(j.native_module_path(), j.native_manifest_path())"
    )
    module, manifest = map(Path, _python(paths, tmp_path).split())
    module.write_bytes(b"not an extension module")
    manifest.write_text("{}")
    out = _python(code, tmp_path).split()
    assert out == ["numba", "True"]
