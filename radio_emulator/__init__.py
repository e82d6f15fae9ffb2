"""rfloc radio emulator: ground truth, the emulated radio channel, scoring and simulation.

The core modules (:mod:`trajectory`, :mod:`arena`, :mod:`channel`, :mod:`scoring`,
:mod:`simulation`) are pure: no Zenoh, msgpack or clock. Command-line tools and plots live at the
edges (:mod:`sim_cli`, :mod:`plots`, :mod:`report`).
"""
