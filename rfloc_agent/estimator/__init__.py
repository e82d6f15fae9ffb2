"""What one robot computes: the pure estimation core (``docs/design.md`` §4).

Ranging EKFs (:mod:`~rfloc_agent.estimator.ranging`), the shared rows of D and V
(:mod:`~rfloc_agent.estimator.rows`), classical MDS, weighted SMACOF, alignment, the
covariance, the Kalman tracker, the three profiles (``paper``, ``improved``, ``uwb``) and
their configuration, the windowed positions stage (:mod:`~rfloc_agent.estimator.window`),
the numerical kernels' compilation (:mod:`~rfloc_agent.estimator.jit`) and
:class:`~rfloc_agent.estimator.core.AgentCore`, which ties them into one robot's estimator.
No Zenoh, msgpack, clock or logging setup; imports :mod:`rfloc_agent.wire` only.
"""
