"""rfloc radio emulator: the world, the emulator process, evaluation and the team's tools.

Four wings (the import rule between them is ``docs/design.md`` §9, enforced by
``tests/architecture/test_imports.py``):

* :mod:`radio_emulator.world` — ground truth and the radio: trajectories, arenas, scenarios, the
  channel model, the emulated medium, the run's specification and the shipped data. Pure.
* :mod:`radio_emulator.evaluation` — scoring, reports, plots and the in-process simulation
  (``rfloc sim``).
* :mod:`radio_emulator.emulator` — the ``radio-emulator`` process: the medium over Zenoh.
* :mod:`radio_emulator.tools` — what drives or watches a team: the launcher and team harness,
  recordings, the live view, ROS 2 bags, animations and the kernel build.

:mod:`radio_emulator.command` is the ``rfloc`` command, whose subcommands name these.
"""
