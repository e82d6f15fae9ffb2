"""rfloc agent: one robot's estimator and its part of the team protocol.

The core modules are pure: no Zenoh, msgpack, wall clock, logging setup or other I/O.
:class:`~rfloc_agent.core.AgentCore` is the estimator (docs/design.md §4), driven unchanged by
the in-process simulator and, through :class:`~rfloc_agent.session.AgentSession` (the protocol
rules of docs/design.md §2, events in and actions out), by the Zenoh runtime
(:mod:`rfloc_agent.runtime`). The message types are :mod:`rfloc_agent.messages`.

Equation numbers ``(Eq. N)`` refer to L. Oliveira and L. Almeida, "RF-based Relative Position
Estimation in Mobile Ad-Hoc Networks with Confidence Regions".
"""

from rfloc_agent.config import AgentConfig, RangingConfig
from rfloc_agent.core import AgentCore
from rfloc_agent.messages import Estimate, Row
from rfloc_agent.profiles import PROFILES
from rfloc_agent.session import AgentSession

__all__ = [
    "PROFILES",
    "AgentConfig",
    "AgentCore",
    "AgentSession",
    "Estimate",
    "RangingConfig",
    "Row",
]
