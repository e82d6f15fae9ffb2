"""rfloc radio emulator: ground truth, the emulated radio medium, scoring and simulation.

The core modules (:mod:`trajectory`, :mod:`arena`, :mod:`channel`, :mod:`medium`, :mod:`runs`,
:mod:`scoring`, :mod:`simulation`) are pure: no Zenoh, msgpack or clock. The Zenoh runtime
(:mod:`runtime`), the command lines (:mod:`emulator_cli`, :mod:`sim_cli`, :mod:`launch`), the
team harness (:mod:`harness`), the report and the plots live at the edges. See
docs/design.md §9 for the module map.
"""
