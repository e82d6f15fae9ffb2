"""Just-in-time compilation of the numerical kernels with numba.

The estimator's inner loops (Jacobi eigen-decomposition for MDS, the Eq. 6-9 alignment, the
Kalman updates) run on tiny matrices, where numpy's per-call overhead dominates; numba compiles
them to machine code once and caches the result next to the source (``__pycache__``).

Set ``RFLOC_NO_JIT=1`` to run the same kernels as plain Python (slow, but steppable in a
debugger); results agree to rounding.

**The rule for kernels** (``docs/design.md`` §9): a function compiled with :func:`njit` is a
*kernel* and its name ends in ``_kernel``. A kernel checks nothing: shapes, dtypes, contiguity
and finiteness are its caller's job, and many write their results into output arrays they are
given. A kernel that other modules call is public (``mds_kernel``); one used only inside its
module has a leading underscore (``_jacobi_eigh_kernel``), which there means private and
nothing else. Where callers outside the hot path need one, a checked front-end with the plain
name stands beside the kernel (:func:`rfloc_agent.mds.classical_mds` over ``mds_kernel``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

JIT_ENABLED = os.environ.get("RFLOC_NO_JIT", "") not in ("1", "true", "yes")

if JIT_ENABLED:
    from numba import njit as _numba_njit

    def njit(func: F) -> F:
        """Compile ``func`` in nopython mode with an on-disk cache."""
        return _numba_njit(cache=True, nogil=True)(func)  # type: ignore[no-any-return]

else:
    import functools

    import numpy as np

    def njit(func: F) -> F:
        """Run ``func`` as plain Python; unsigned overflow wraps silently, as compiled."""

        @functools.wraps(func)
        def plain(*args: Any, **kwargs: Any) -> Any:
            with np.errstate(over="ignore"):
                return func(*args, **kwargs)

        return plain  # type: ignore[return-value]
