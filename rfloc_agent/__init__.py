"""rfloc agent: the per-robot estimation core.

Everything in this package's core modules is pure: no Zenoh, msgpack, wall clock, logging setup
or other I/O. The distributed runtime and the in-process simulator both drive
:class:`rfloc_agent.core.AgentCore` unchanged.

Equation numbers ``(Eq. N)`` refer to L. Oliveira and L. Almeida, "RF-based Relative Position
Estimation in Mobile Ad-Hoc Networks with Confidence Regions".
"""

from rfloc_agent.config import AgentConfig, RangingConfig
from rfloc_agent.core import AgentCore
from rfloc_agent.messages import Estimate, Row
from rfloc_agent.profiles import PROFILES

__all__ = ["PROFILES", "AgentConfig", "AgentCore", "Estimate", "RangingConfig", "Row"]
