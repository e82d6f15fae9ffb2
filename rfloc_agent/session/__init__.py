"""One robot's part of the team protocol, sans I/O (``docs/design.md`` §2).

:class:`AgentSession` (:mod:`~rfloc_agent.session.agent`) takes decoded events and returns
actions (:mod:`~rfloc_agent.session.actions`); it is composed of the run following and clock
sanity (:mod:`~rfloc_agent.session.runs`), the slot protocol of a run
(:mod:`~rfloc_agent.session.slots`) and the one-agent-per-robot rule
(:mod:`~rfloc_agent.session.claim`). The names below are the session's public face.
"""

from rfloc_agent.session.actions import (
    Action,
    Log,
    PublishEstimate,
    PublishRow,
    SendRangeQuery,
    SessionStats,
    Stop,
)
from rfloc_agent.session.agent import BEHIND_SLOTS, AgentSession
from rfloc_agent.session.claim import CLAIM_WINDOW_S
from rfloc_agent.session.runs import ENDED_RUNS_KEPT
from rfloc_agent.session.slots import EARLY_QUERY_WAIT_S

__all__ = [
    "BEHIND_SLOTS",
    "CLAIM_WINDOW_S",
    "EARLY_QUERY_WAIT_S",
    "ENDED_RUNS_KEPT",
    "Action",
    "AgentSession",
    "Log",
    "PublishEstimate",
    "PublishRow",
    "SendRangeQuery",
    "SessionStats",
    "Stop",
]
