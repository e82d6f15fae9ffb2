"""``rfloc-kernels``: build the native kernel module ahead of time, so that agents, the emulator
and the simulator run without loading numba (``docs/design.md`` §9;
:mod:`rfloc_agent.estimator.jit`).

``rfloc-kernels build`` builds it for this checkout unless it exists (about a minute on 2 cores),
``rfloc-kernels status`` says which backend a process started now would use and where the
module is, ``rfloc-kernels clean`` removes every module built for other sources and numba's
caches of other sources.

The build runs in a child process that compiles just in time (``RFLOC_NATIVE=0``) with an
empty numba cache of its own, so that every kernel a call reaches is compiled there, and drives
every code path that calls a kernel: each profile's estimator on a small and a large team of
the in-process simulator (whose emulated medium also makes the channel's keyed draws and whose
scoring computes the Cramér-Rao bound), and keyed draws with keys of every length in
:data:`KEY_FIELDS`. The signatures with which each kernel was compiled are then compiled ahead
of time by numba's ``pycc`` (:mod:`radio_emulator.tools.aot`) into one extension module, under
the name :func:`rfloc_agent.estimator.jit.native_module_name` gives, in
:func:`rfloc_agent.estimator.jit.kernel_dir`.

Normalisation of the traced signatures: a read-only array becomes writable (the native
function accepts both), a literal its plain type, an omitted argument the type of its default
(:func:`rfloc_agent.estimator.jit.njit` passes the default). A kernel compiled with two signatures
that
stay distinct after this is exported once per signature (``module__name__0``, ``__1``).

Building needs a C compiler (``cc``) and setuptools. Exit codes: 0 on success, 1 when the
build fails, 2 on bad options.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

from rfloc_agent.argtypes import description
from rfloc_agent.estimator import jit

CHILD_MODULE = "radio_emulator.tools.kernels_cli"
"""This module, as the build's child process runs it (``python -m``)."""
STAGE = "stage: "
"""How the child's lines that say what it does now begin."""
BUILD_TIMEOUT_S = 900.0
"""The longest a build may take before it is abandoned [s]."""

KEY_FIELDS = range(1, 9)
"""Lengths of the keys of :mod:`rfloc_agent.estimator.keyed_random` that the native module takes
(its
keys are compiled per length; rfloc's own have 4 and 5 fields)."""
TRACE_TEAMS = (3, 5, 20)
"""Team sizes of the simulations that drive the kernels during the trace."""
TRACE_DURATION_S = 12.0
"""Simulated seconds per traced simulation: past the scoring's link warm-up (10 s), so that the
bound with the links' actual errors is computed too."""


def _stage(text: str) -> None:
    """Tell the parent (:func:`build`) what the child does now: one line on standard output."""
    print(f"{STAGE}{text}", flush=True)


def _drive_kernels() -> None:
    """Call every kernel that Python calls, in this (just-in-time) process."""
    from radio_emulator.evaluation.simulation import run
    from radio_emulator.world.arena import cyberrescue_arena, generate_trajectory
    from radio_emulator.world.channel import warm_up_draws
    from radio_emulator.world.spec import RunSpec
    from rfloc_agent.estimator import keyed_random
    from rfloc_agent.estimator.core import warm_up
    from rfloc_agent.estimator.profiles import PROFILES, AgentConfig

    _stage("compiling the keyed draws")
    warm_up_draws()
    for length in KEY_FIELDS:
        key = tuple(range(length))
        keyed_random.normal(*key)
        keyed_random.uniform(*key)
        keyed_random.normals(key, 3)
        keyed_random.uniforms(key, 3)
    for profile in PROFILES:
        _stage(f"compiling the {profile} profile's kernels")
        warm_up(AgentConfig(profile=profile))
        for n in TRACE_TEAMS:
            _stage(f"tracing the {profile} profile on {n} robots")
            trajectory = generate_trajectory(cyberrescue_arena("F"), n, TRACE_DURATION_S, seed=n)
            run(RunSpec(trajectory, n, TRACE_DURATION_S), AgentConfig(profile=profile))


def _normalised(dispatcher, signature):  # type: ignore[no-untyped-def]
    """The traced ``signature`` of ``dispatcher`` as a full signature the native module exports."""
    import inspect

    from numba import typeof
    from numba.core import types

    parameters = list(inspect.signature(dispatcher.py_func).parameters.values())
    args = []
    for parameter, arg in zip(parameters, signature, strict=False):
        if isinstance(arg, types.Omitted):
            arg = typeof(parameter.default)
        elif isinstance(arg, types.Literal):
            arg = arg.literal_type
        if isinstance(arg, types.Array) and not arg.mutable:
            arg = arg.copy(readonly=False)
        args.append(arg)
    return_type = dispatcher.overloads[signature].signature.return_type
    return return_type(*args)


def _arg_spec(arg) -> str:  # type: ignore[no-untyped-def]
    """How :mod:`rfloc_agent.estimator.jit` checks a Python argument against numba type ``arg``.

    ``array:<dtype>:<ndim>:<C|F>``, ``tuple:<length>``, ``int``, ``uint``, ``float`` or
    ``bool``: a native function reinterprets whatever it is given, so the wrong one must never
    reach it.
    """
    from numba.core import types

    if isinstance(arg, types.Array):
        if arg.layout not in ("C", "F"):
            raise TypeError(f"a native kernel needs contiguous arrays, not {arg}")
        return f"array:{arg.dtype}:{arg.ndim}:{arg.layout}"
    if isinstance(arg, types.UniTuple) and isinstance(arg.dtype, types.Integer):
        return f"tuple:{arg.count}"
    if isinstance(arg, types.Boolean):
        return "bool"
    if isinstance(arg, types.Integer):
        return "uint" if not arg.signed else "int"
    if isinstance(arg, types.Float):
        return "float"
    raise TypeError(f"no native argument check for numba type {arg}")


def _compile_traced(output_dir: Path, module_name: str) -> list[str]:
    """Trace the kernels in this process and compile them into ``output_dir``; returns exports."""
    from numba.core.registry import CPUDispatcher

    from radio_emulator.tools.aot import ahead_of_time_compiler, compile_module

    _drive_kernels()
    compiler = ahead_of_time_compiler(module_name, output_dir)
    exported = []
    manifest: dict[str, list[dict[str, object]]] = {}
    for name in sorted(sys.modules):
        if not name.startswith("rfloc_agent."):
            continue
        for obj in vars(sys.modules[name]).values():
            if not isinstance(obj, CPUDispatcher) or obj.__module__ != name:
                continue
            signatures = []
            for traced in obj.signatures:
                full = _normalised(obj, traced)
                if all(str(full) != str(seen) for seen in signatures):
                    signatures.append(full)
            for variant, signature in enumerate(signatures):
                export = jit.export_name(obj.py_func, variant if len(signatures) > 1 else None)
                compiler.export(export, signature)(obj.py_func)
                exported.append(f"{export} {signature}")
                manifest.setdefault(jit.export_name(obj.py_func), []).append(
                    {"export": export, "args": [_arg_spec(a) for a in signature.args]}
                )
    _stage(f"compiling {len(exported)} kernel signatures ahead of time")
    compile_module(compiler)
    (output_dir / f"{module_name}.json").write_text(json.dumps(manifest, indent=1, sort_keys=True))
    return sorted(exported)


def build(verbose: bool = False, progress: Callable[[str], None] | None = None) -> Path:
    """Build the native module for this checkout unless it exists; returns its path.

    Parameters
    ----------
    verbose : bool
        Print every exported signature at the end.
    progress : callable, optional
        Called with each stage of the build as it starts (``"tracing the paper profile on 5
        robots"``) and its elapsed time, so that a user waiting a minute sees it move.

    Raises
    ------
    RuntimeError
        If the build fails (the compiler's output is in the message).
    subprocess.TimeoutExpired
        If it takes longer than :data:`BUILD_TIMEOUT_S`.
    """
    target = jit.native_module_path()
    if target.is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with (
        tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as scratch,
        tempfile.TemporaryFile("w+") as errors,
    ):
        # A cache of its own makes numba compile every kernel, those only kernels call too.
        env = dict(os.environ, RFLOC_NATIVE="0", NUMBA_CACHE_DIR=str(Path(scratch) / "numba"))
        env.pop("RFLOC_NO_JIT", None)
        output = []
        # Popen's exit closes its pipe and waits for it: the child is killed first if still
        # running (an error, or the timeout's timer)
        with (
            subprocess.Popen(
                [sys.executable, "-m", CHILD_MODULE, "--child", scratch, jit.native_module_name()],
                env=env,
                stdout=subprocess.PIPE,
                stderr=errors,
                text=True,
            ) as child,
            contextlib.ExitStack() as cleanup,
        ):
            cleanup.callback(_kill_if_running, child)
            timer = threading.Timer(BUILD_TIMEOUT_S, child.kill)
            timer.start()
            cleanup.callback(timer.cancel)
            assert child.stdout is not None
            for line in child.stdout:
                if line.startswith(STAGE):
                    if progress is not None:
                        elapsed = time.perf_counter() - start
                        progress(f"{line[len(STAGE) :].rstrip()} ({elapsed:.0f} s)")
                else:
                    output.append(line)
            returncode = child.wait()
        if time.perf_counter() - start >= BUILD_TIMEOUT_S:
            raise subprocess.TimeoutExpired(child.args, BUILD_TIMEOUT_S)
        if verbose:
            print("".join(output), end="")
        built = Path(scratch) / target.name
        manifest = Path(scratch) / jit.native_manifest_path().name
        if returncode != 0 or not built.is_file() or not manifest.is_file():
            errors.seek(0)
            raise RuntimeError(
                f"building the native kernels failed (exit {returncode}); it needs a C "
                f"compiler and setuptools:\n{errors.read().strip()[-4000:]}"
            )
        # the manifest first: a module is only loaded beside its manifest
        os.replace(manifest, jit.native_manifest_path())
        os.replace(built, target)
    return target


def _kill_if_running(child: subprocess.Popen) -> None:
    if child.poll() is None:
        child.kill()
        child.wait()


def _child(output_dir: Path, module_name: str) -> None:
    start = time.perf_counter()
    exported = _compile_traced(output_dir, module_name)
    for line in exported:
        print(line)
    print(f"{len(exported)} kernel signatures compiled in {time.perf_counter() - start:.0f} s")


def clean() -> list[Path]:
    """Remove the native modules (and manifests) built for other sources, and numba's caches
    of other sources (:func:`rfloc_agent.estimator.jit.numba_cache_dir`); returns them."""
    keep = {jit.native_module_path().name, jit.native_manifest_path().name}
    removed = []
    for path in sorted(jit.kernel_dir().glob("rfloc_kernels_*")):
        if path.name not in keep and path.is_file():
            path.unlink()
            removed.append(path)
    current = jit.numba_cache_dir()
    for path in sorted(jit.numba_caches().glob("rfloc_kernels_*")):
        if path != current and path.is_dir():
            shutil.rmtree(path)
            removed.append(path)
    return removed


def build_parser(prog: str = "rfloc-kernels") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=description(__doc__))
    parser.add_argument(
        "action",
        nargs="?",
        choices=("build", "status", "clean"),
        help="build the module for this checkout, say which backend a process would use, or "
        "remove modules and caches of other sources",
    )
    parser.add_argument("--verbose", action="store_true", help="list the compiled signatures")
    parser.add_argument(
        "--quiet", action="store_true", help="build: say nothing when the module is up to date"
    )
    parser.add_argument("--child", nargs=2, metavar=("DIR", "MODULE"), help=argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None, prog: str = "rfloc-kernels") -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    if args.child:  # the build's own child process
        _child(Path(args.child[0]), args.child[1])
        return 0
    if args.action is None:
        parser.error("say build, status or clean")
    path = jit.native_module_path()
    if args.action == "status":
        print(f"backend of a process started now: {_backend_now()}")
        state = "built" if path.is_file() else "not built"
        print(f"native module for these sources: {path} ({state})")
        print(f"numba's cache for these sources: {jit.numba_cache_dir()}")
        return 0
    if args.action == "clean":
        for removed in clean():
            print(f"removed {removed}")
        return 0
    built_before = path.is_file()
    start = time.perf_counter()
    try:
        build(verbose=args.verbose, progress=_say)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 1
    if built_before:
        if not args.quiet:
            print(f"up to date: {path}")
    else:
        print(f"built {path} in {time.perf_counter() - start:.0f} s")
    return 0


def _say(stage: str) -> None:
    print(f"rfloc kernels: {stage}", file=sys.stderr, flush=True)


def _backend_now() -> str:
    """The backend a fresh process picks with this environment (this one decided at import)."""
    probe = "from rfloc_agent.estimator.jit import kernel_backend; print(kernel_backend())"
    done = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    return done.stdout.strip() or f"unknown ({done.stderr.strip()[-200:]})"


if __name__ == "__main__":
    sys.exit(main())
