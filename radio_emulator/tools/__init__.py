"""What drives or watches a team (``docs/design.md`` §6 and §9): the launcher and team harness,
recordings (record, replay, report), the live view, ROS 2 bags, animations and the kernel
build. May import every other wing; nothing imports it but :mod:`radio_emulator.command`.
"""
