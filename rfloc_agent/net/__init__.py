"""How messages travel: Zenoh sessions and security (``docs/design.md`` §1, §8).

:mod:`~rfloc_agent.net.transport` (Zenoh configuration, endpoints, publishers and
subscribers), :mod:`~rfloc_agent.net.security` (mTLS certificates, access control lists) and
:mod:`~rfloc_agent.net.certs_cli` (``rfloc certs``). Imports :mod:`rfloc_agent.wire` only; no
numba.
"""
