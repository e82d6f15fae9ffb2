"""The ``radio-emulator`` process (``docs/design.md`` §5): the emulated medium over Zenoh, its
clock in lockstep or real time, its claims and checks, and its command line. Imports the world,
evaluation (it scores the estimates it relays) and the agent's wire and net.
"""
