"""One robot's part of the team protocol, sans I/O (``docs/design.md`` §2).

:class:`~rfloc_agent.session.agent.AgentSession` takes decoded events and returns actions
(:mod:`~rfloc_agent.session.actions`); it is composed of the run following and clock sanity
(:mod:`~rfloc_agent.session.runs`), the slot protocol of a run
(:mod:`~rfloc_agent.session.slots`) and the one-agent-per-robot rule
(:mod:`~rfloc_agent.session.claim`). Import each from its module.
"""
