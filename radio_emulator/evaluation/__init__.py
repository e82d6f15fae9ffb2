"""How well a team did (``docs/design.md`` §6): recording a run's estimates, scoring them
against the truth, the report, its figures, results files, latency histograms and the
in-process simulation (``rfloc sim``). Imports :mod:`radio_emulator.world` and the agent's
packages.
"""
