"""Compilation of the numerical kernels: numba just in time, or a native module built ahead.

The estimator's inner loops (Jacobi eigen-decomposition for MDS, the Eq. 6-9 alignment, the
Kalman updates) run on tiny matrices, where numpy's per-call overhead dominates; numba compiles
them to machine code once and caches the result on disk (:func:`numba_cache_dir`, one cache per
version of the sources).

Loading numba costs a process about 130 MB (its LLVM library and, at the first kernel call,
its typing and target machinery), most of an agent's memory. ``rfloc kernels build``
(:mod:`radio_emulator.tools.kernels_cli`) therefore compiles the same kernels ahead of time into one
native extension module (``docs/design.md`` §9). When that module exists for the sources in
this checkout, :func:`njit` hands out its functions and the process never imports numba. Its
name carries a hash of the sources the kernels are compiled from (:func:`kernel_sources`), the
numba version, Python and the CPU, so a module built for other sources is never used; without
one, everything runs as before, just in time.

Environment:

* ``RFLOC_NO_JIT=1`` runs the kernels as plain Python (slow, but steppable in a debugger);
  results agree to rounding.
* ``RFLOC_NATIVE=0`` ignores the native module (just-in-time compilation only).
* ``RFLOC_KERNEL_DIR`` is where the native module is built and looked for (default
  ``$XDG_CACHE_HOME/rfloc/kernels``, else ``~/.cache/rfloc/kernels``).

**The rule for kernels** (``docs/design.md`` §9): a function compiled with :func:`njit` is a
*kernel* and its name ends in ``_kernel``. A kernel checks nothing: shapes, dtypes, contiguity
and finiteness are its caller's job, and many write their results into output arrays they are
given. A kernel that other modules call is public (``mds_kernel``); one used only inside its
module has a leading underscore (``_jacobi_eigh_kernel``), which there means private and
nothing else. Where callers outside the hot path need one, a checked front-end with the plain
name stands beside the kernel (:func:`rfloc_agent.estimator.mds.classical_mds` over ``mds_kernel``).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.metadata
import importlib.util
import json
import os
import platform
import re
import sys
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])

JIT_ENABLED = os.environ.get("RFLOC_NO_JIT", "") not in ("1", "true", "yes")
NATIVE_WANTED = JIT_ENABLED and os.environ.get("RFLOC_NATIVE", "") not in ("0", "false", "no")
PACKAGE_ROOT = Path(__file__).resolve().parent.parent
"""The directory of the ``rfloc_agent`` package."""


def _user_cache() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")) / "rfloc"


def kernel_dir() -> Path:
    """The directory of the native kernel module (``RFLOC_KERNEL_DIR`` or the user's cache)."""
    configured = os.environ.get("RFLOC_KERNEL_DIR")
    if configured:
        return Path(configured)
    return _user_cache() / "kernels"


def numba_caches() -> Path:
    """The directory of numba's caches, one per version of the sources (:func:`numba_cache_dir`)."""
    return _user_cache() / "numba"


def numba_cache_dir() -> Path:
    """Where numba caches the kernels compiled from these sources (unless ``NUMBA_CACHE_DIR``
    says otherwise): named like the native module, after the files the kernels are compiled
    from (:func:`kernel_sources`).

    numba invalidates a kernel's cache when the kernel's own file changes, not when a kernel
    it calls in another file does (an edited ``smacof.py`` left ``measurement.py``'s cached
    kernels running the old SMACOF); a cache per version of the sources never serves a kernel
    compiled from others.
    """
    return numba_caches() / native_module_name()


def _cpu_fingerprint() -> str:
    """The machine and, on Linux, its CPU's feature flags (the module is built for this CPU)."""
    flags = ""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as info:
            for line in info:
                if line.startswith(("flags", "Features")):
                    flags = line
                    break
    except OSError:
        pass
    return f"{platform.machine()} {flags}"


_IMPORT_RE = re.compile(
    r"^[ \t]*(?:from[ \t]+rfloc_agent((?:\.\w+)*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)"
    r"|import[ \t]+rfloc_agent((?:\.\w+)+))",
    re.MULTILINE,
)
"""An import of the package or one of its modules, anywhere in a file (also inside functions):
the module, the names imported (from ... import), or the module of ``import rfloc_agent.x``."""


def _package_modules() -> dict[str, Path]:
    """Every module of the package by its dotted name below it (``estimator.smacof``; a
    package's ``__init__`` by the package's name, the top one as ``""``)."""
    modules = {}
    for path in PACKAGE_ROOT.rglob("*.py"):
        parts = path.relative_to(PACKAGE_ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def _package_imports(source: Path, modules: Mapping[str, Path]) -> tuple[set[str], bool]:
    """The modules of the package that ``source`` imports, by dotted name below the package
    (:func:`_package_modules`), and whether it imports :func:`njit` or a kernel (a name
    ending in ``_kernel``).

    Read as text, not parsed (parsing every file cost a process 70-110 ms at import): an
    import-like line in a string or comment can only add a file to :func:`kernel_sources`.
    """
    found: set[str] = set()
    kernels = False
    for module, names, imported in _IMPORT_RE.findall(source.read_text(encoding="utf-8")):
        if imported:
            found.add(imported[1:])
            continue
        module = module[1:]
        found.add(module)
        words = [w for w in re.findall(r"\w+", re.sub(r"#[^\n]*", "", names)) if w != "as"]
        for word in words:  # from rfloc_agent.estimator import smacof
            submodule = f"{module}.{word}" if module else word
            if submodule in modules:
                found.add(submodule)
        kernels |= any(w == "njit" or w.endswith("_kernel") for w in words)
    return found, kernels


def kernel_sources() -> list[Path]:
    """The source files the native module depends on: this module, every module of the package
    that defines or calls a kernel (it imports :func:`njit` or a ``*_kernel``: the calls give
    the types the module is built for), and every module of the package that those import,
    transitively (a kernel reads another module's constants as compile-time constants).

    The adapters (the runtime, the session, the codec, the command lines) are not among them, so
    an edit there leaves the native module in use.
    """
    modules = _package_modules()
    parsed = {name: _package_imports(path, modules) for name, path in modules.items()}
    imports = {name: found for name, (found, _) in parsed.items()}
    todo = [__name__.partition(".")[2]] + [name for name, (_, kernels) in parsed.items() if kernels]
    needed: set[str] = set()
    while todo:
        name = todo.pop()
        if name in needed or name not in modules:
            continue
        needed.add(name)
        todo.extend(imports[name])
    return sorted(modules[name] for name in needed)


def native_module_name() -> str:
    """Name of the native module that matches this checkout, numba, Python and CPU.

    Any edit of a file the kernels are compiled from (:func:`kernel_sources`), or another
    numba, numpy or Python, changes it, so a stale module is never loaded (a rebuild is
    ``rfloc kernels build``).
    """
    digest = hashlib.sha256()
    for source in kernel_sources():
        digest.update(source.relative_to(PACKAGE_ROOT).as_posix().encode())
        digest.update(source.read_bytes())
    versions = []
    for package in ("numba", "numpy"):
        try:
            versions.append(importlib.metadata.version(package))
        except importlib.metadata.PackageNotFoundError:
            versions.append("none")
    digest.update(f"{versions} {sys.version} {_cpu_fingerprint()}".encode())
    return f"rfloc_kernels_{digest.hexdigest()[:16]}"


def _native_files(name: str) -> tuple[Path, Path]:
    """The native module named ``name`` and its manifest [files]."""
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return kernel_dir() / f"{name}{suffix}", kernel_dir() / f"{name}.json"


def native_module_path() -> Path:
    """Where the native module that matches this checkout is (or would be) [file]."""
    return _native_files(native_module_name())[0]


def native_manifest_path() -> Path:
    """The native module's manifest: each kernel's exports and their argument types [file]."""
    return _native_files(native_module_name())[1]


def export_name(func: Callable[..., Any], variant: int | None = None) -> str:
    """The name under which the native module exports kernel ``func`` (``module__name``)."""
    name = f"{func.__module__.rsplit('.', 1)[-1]}__{func.__name__}"
    return name if variant is None else f"{name}__{variant}"


def _load_native() -> tuple[ModuleType, dict[str, Any]] | None:
    if not NATIVE_WANTED:
        return None
    path, manifest = _native_files(native_module_name())  # one hash of the sources, not two
    if not (path.is_file() and manifest.is_file()):
        return None
    try:
        spec = importlib.util.spec_from_file_location(path.name.split(".")[0], path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module, json.loads(manifest.read_text())
    except (ImportError, OSError, ValueError, AssertionError) as error:
        warnings.warn(
            f"cannot load the native kernels {path} ({error}); compiling just in time "
            "instead (`rfloc kernels clean` and `rfloc kernels build` make them again)",
            RuntimeWarning,
            stacklevel=2,
        )
        return None


_NATIVE = _load_native()


def kernel_backend() -> str:
    """How this process runs its kernels: ``"native"``, ``"numba"`` or ``"python"``."""
    if not JIT_ENABLED:
        return "python"
    return "native" if _NATIVE is not None else "numba"


def compile_notice() -> str | None:
    """What to tell the user when this process must compile its kernels just in time with no
    cache for these sources (about 30 s on 2 cores before it can do anything); None when it
    will only load them (native module, or numba's cache of these sources)."""
    if kernel_backend() != "numba":
        return None
    cache = Path(os.environ.get("NUMBA_CACHE_DIR") or numba_cache_dir())
    if cache.is_dir() and any(cache.rglob("*.nbi")):
        return None
    return (
        "compiling the numerical kernels just in time (about 30 s, once per version of the "
        "sources); `rfloc kernels build` builds them ahead of time for every process"
    )


def _argument_test(spec: str, name: str) -> str:
    """A Python expression true when argument ``name`` is what ``spec`` says the native
    function takes (``spec`` as :mod:`radio_emulator.tools.kernels_cli` writes it)."""
    kind, *detail = spec.split(":")
    if kind == "array":
        dtype, ndim, layout = np.dtype(detail[0]), int(detail[1]), detail[2]
        contiguous = "c_contiguous" if layout == "C" else "f_contiguous"
        return (
            f"(type({name}) is ndarray and {name}.ndim == {ndim} and "
            f"({name}.dtype is dt_{dtype.name} or {name}.dtype == dt_{dtype.name}) and "
            f"{name}.flags.{contiguous})"
        )
    if kind == "tuple":
        return f"(type({name}) is tuple and len({name}) == {int(detail[0])})"
    if kind == "bool":
        return f"isinstance({name}, (bool, bool_))"
    if kind in ("int", "uint"):
        return f"(isinstance({name}, (int, integer)) and not isinstance({name}, bool))"
    if kind == "float":
        return f"isinstance({name}, (float, int, floating, integer))"
    raise ValueError(f"unknown native argument type {spec!r}")


_CHECK_NAMESPACE: dict[str, Any] = {
    "ndarray": np.ndarray,
    "bool_": np.bool_,
    "integer": np.integer,
    "floating": np.floating,
    **{f"dt_{dtype}": np.dtype(dtype) for dtype in ("float64", "int64", "uint64", "bool")},
}
"""What the generated argument checks refer to."""


def _native_kernel(func: Callable[..., Any]) -> Callable[..., Any]:
    """``func``'s compiled twin from the native module, argument types checked on each call.

    A native function reinterprets whatever it is given (an int array as floats, a 4-tuple as
    a 5-tuple), so every call is checked against the manifest. The wrapper is one generated
    function with ``func``'s parameters and defaults: for each exported signature, one test of
    every argument (about 0.1 us each) and the call, so that a call costs about what numba's
    own dispatch does.
    """
    assert _NATIVE is not None
    module, manifest = _NATIVE
    qualified = f"{func.__module__}.{func.__name__}"
    entries = manifest.get(export_name(func), ())
    if not entries:

        def missing(*args: Any, **kwargs: Any) -> Any:
            raise RuntimeError(
                f"kernel {qualified} is not in the native module {native_module_path()}: "
                "rebuild it with `rfloc kernels build`, or set RFLOC_NATIVE=0 to compile "
                "just in time"
            )

        return functools.wraps(func)(missing)
    params = func.__code__.co_argcount
    defaults = func.__defaults__ or ()
    names = [f"a{k}" for k in range(params)]
    first_default = params - len(defaults)
    signature = ", ".join(
        name if k < first_default else f"{name}=d{k - first_default}"
        for k, name in enumerate(names)
    )
    namespace: dict[str, Any] = {
        **_CHECK_NAMESPACE,
        **{f"d{k}": value for k, value in enumerate(defaults)},
        "_refuse": lambda *args: _refuse(qualified, args),
    }
    lines = [f"def {func.__name__}({signature}):"]  # named so in Python's own errors
    for k, entry in enumerate(entries):
        specs = entry["args"]
        if len(specs) != params:
            continue  # not callable with this function's parameters
        namespace[f"n{k}"] = getattr(module, entry["export"])
        tests = " and ".join(_argument_test(s, n) for s, n in zip(specs, names, strict=True))
        lines.append(f"    if {tests or 'True'}:\n        return n{k}({', '.join(names)})")
    lines.append(f"    return _refuse({', '.join(names)})")
    exec("\n".join(lines), namespace)
    return functools.wraps(func)(namespace[func.__name__])


def _refuse(qualified: str, args: tuple[Any, ...]) -> Any:
    raise TypeError(
        f"kernel {qualified} has no native version for arguments "
        f"{tuple(_describe(a) for a in args)}"
    )


def _describe(arg: Any) -> str:
    if isinstance(arg, np.ndarray):
        order = "C" if arg.flags.c_contiguous else "F" if arg.flags.f_contiguous else "A"
        return f"array({arg.dtype}, {arg.ndim}d, {order})"
    if isinstance(arg, tuple):
        return f"tuple of {len(arg)}"
    return type(arg).__name__


if _NATIVE is not None:

    def njit(func: F) -> F:
        """``func``'s twin from the native module built ahead of time."""
        return _native_kernel(func)  # type: ignore[return-value]

elif JIT_ENABLED:
    import numba
    from numba import njit as _numba_njit

    if not os.environ.get("NUMBA_CACHE_DIR"):
        numba.config.CACHE_DIR = str(numba_cache_dir())

    def njit(func: F) -> F:
        """Compile ``func`` in nopython mode with an on-disk cache."""
        return _numba_njit(cache=True, nogil=True)(func)  # type: ignore[no-any-return]

else:

    def njit(func: F) -> F:
        """Run ``func`` as plain Python; unsigned overflow wraps silently, as compiled."""

        @functools.wraps(func)
        def plain(*args: Any, **kwargs: Any) -> Any:
            with np.errstate(over="ignore"):
                return func(*args, **kwargs)

        return plain  # type: ignore[return-value]
