"""The one home of ``numba.pycc``, numba's ahead-of-time compiler (``docs/design.md`` §9).

``pycc`` is pending deprecation upstream and has no option to release the GIL; rfloc uses it
for the native kernel module (:mod:`radio_emulator.tools.kernels_cli`) with two adaptations,
both checked here rather than trusted:

* only numba's pending-deprecation warning is silenced (any other warning shows);
* every export is compiled with ``release_gil`` set, by handing ``pycc`` a subclass of numba's
  compiler ``Flags``. ``pycc`` builds its flags as ``Flags()`` from its own module's name: if a
  numba release stops doing so, :func:`ahead_of_time_compiler` raises instead of building
  kernels that hold the GIL (60-100 ms stalls of a process's Zenoh callbacks). numba is pinned
  to the versions tested (``pyproject.toml``), and ``tests/agent/test_native.py`` checks that a
  built kernel lets another thread run.
"""

from __future__ import annotations

import inspect
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def _pending_deprecation_silenced() -> Any:
    from numba.core.errors import NumbaPendingDeprecationWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        yield


def _release_the_gil(pycc_compiler: Any) -> None:
    """Make ``pycc`` compile every export as ``nogil``, as :func:`rfloc_agent.estimator.jit.njit`
    does, or raise if this numba's ``pycc`` does not build its flags the way this relies on."""
    from numba.core.compiler import Flags

    if getattr(pycc_compiler, "Flags", None) is not Flags or "Flags()" not in inspect.getsource(
        pycc_compiler
    ):
        raise RuntimeError(
            "this numba's pycc no longer builds its compiler flags as `Flags()`: the native "
            "kernels would hold the GIL; use a numba version pinned in pyproject.toml"
        )

    class NoGilFlags(Flags):  # type: ignore[misc]
        def __init__(self, *args: object, **kwargs: object) -> None:
            super().__init__(*args, **kwargs)
            self.release_gil = True

    pycc_compiler.Flags = NoGilFlags


def ahead_of_time_compiler(module_name: str, output_dir: Path) -> Any:
    """A ``numba.pycc.CC`` for extension module ``module_name`` in ``output_dir``, built for
    this CPU, whose exports release the GIL.

    Raises
    ------
    RuntimeError
        If this numba's ``pycc`` cannot be made to release the GIL.
    """
    with _pending_deprecation_silenced():
        from numba.pycc import CC
        from numba.pycc import compiler as pycc_compiler

    _release_the_gil(pycc_compiler)
    compiler = CC(module_name)
    compiler.output_dir = str(output_dir)
    compiler.target_cpu = "host"
    compiler.verbose = False
    return compiler


def compile_module(compiler: Any) -> None:
    """Compile ``compiler``'s exports into its extension module."""
    with _pending_deprecation_silenced():
        compiler.compile()
