"""rfloc agent: one robot's estimator and its part of the team protocol.

The package has three wings and the agent's process around them (the import rule between them
is ``docs/design.md`` §9, enforced by ``tests/architecture/test_imports.py``):

* :mod:`rfloc_agent.wire` — what travels: the message types, their codec and key expressions,
  the TDMA schedule. Pure, no numba.
* :mod:`rfloc_agent.net` — how it travels: Zenoh sessions and their configuration, mTLS and
  access control, the ``rfloc certs`` tool.
* :mod:`rfloc_agent.estimator` — what a robot computes (the pure core, ``docs/design.md`` §4):
  ranging EKFs, rows, MDS, SMACOF, alignment, covariance, tracker, profiles, the numerical
  kernels and :class:`~rfloc_agent.estimator.core.AgentCore`.
* :mod:`rfloc_agent.session` (the protocol rules, sans I/O), :mod:`rfloc_agent.runtime` (the
  Zenoh shell) and :mod:`rfloc_agent.cli` (``rfloc-agent``) make the process.

Importing this package loads nothing: the names below are resolved on first use, so that the
wire and the certificate tools never pay for the estimator's numerical kernels.

Equation numbers ``(Eq. N)`` refer to L. Oliveira and L. Almeida, "RF-based Relative Position
Estimation in Mobile Ad-Hoc Networks with Confidence Regions".
"""

from __future__ import annotations

import importlib
import os
from typing import Any

# One BLAS thread unless the user chose otherwise, set before numpy loads (docs/design.md §10):
# the estimator's linear algebra is small (the window of §4.11: matrices of a few hundred
# rows), and BLAS threads on a robot's few cores only contend with the other agents and Zenoh
# (a window's solve took twice as long with two threads on two busy cores).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

_LAZY = {
    "AgentConfig": "rfloc_agent.estimator.profiles",
    "RangingConfig": "rfloc_agent.estimator.ranging",
    "PROFILES": "rfloc_agent.estimator.profiles",
    "AgentCore": "rfloc_agent.estimator.core",
    "AgentSession": "rfloc_agent.session.agent",
    "Estimate": "rfloc_agent.wire.messages",
    "Row": "rfloc_agent.wire.messages",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rfloc_agent' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
