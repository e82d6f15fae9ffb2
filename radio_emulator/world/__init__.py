"""Ground truth and the radio (``docs/design.md`` §5): trajectories, arenas, named scenarios, the
channel model (Eq. 18-20), the emulated medium, the run's specification and the shipped data
(``data/SOURCES.md``). Pure: no Zenoh, msgpack or clock; imports :mod:`rfloc_agent.wire` and
:mod:`rfloc_agent.estimator` (its keyed draws) only.
"""
