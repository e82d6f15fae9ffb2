"""What travels between the processes of a team (``docs/design.md`` §2, §3).

:mod:`~rfloc_agent.wire.messages` (the message types), :mod:`~rfloc_agent.wire.protocol` (their
msgpack codec, the wire schema and the Zenoh key expressions) and
:mod:`~rfloc_agent.wire.tdma` (the slot schedule and ranging schedules). Pure: no Zenoh session,
no clock, no numba; it imports nothing else of rfloc.
"""
