"""``rfloc``: one command for every tool, in the way of ``git`` and ``ros2``.

``rfloc <command> [options]`` runs one tool; ``rfloc <command> --help`` lists its options.
Commands are loaded only when they run, so ``rfloc --help`` imports no tool, no numba and no
Zenoh. ``rfloc-agent`` and ``radio-emulator`` stay the process names of a deployment (systemd
units, logs); the other ``rfloc-*`` scripts from before ``rfloc <command>`` still work, each
after a deprecation notice (:data:`LEGACY_SCRIPTS`).
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Command:
    """One ``rfloc`` command: where its ``main(argv) -> int`` is and what it does."""

    module: str
    summary: str
    function: str = "main"

    def run(self, prog: str, argv: list[str]) -> int:
        """Import the command's module and run it as ``prog`` with ``argv``."""
        main = getattr(importlib.import_module(self.module), self.function)
        return int(main(argv, prog=prog) or 0)


RECORDING = {
    "record": Command("radio_emulator.tools.record_cli", "record a running team to an MCAP file"),
    "replay": Command("radio_emulator.tools.replay_cli", "publish a recording back onto Zenoh"),
    "report": Command("radio_emulator.tools.report_cli", "score a recording: the run's report"),
    "to-ros2": Command("radio_emulator.tools.ros2_bag", "export a recording as a ROS 2 bag"),
}
"""``rfloc recording <verb>``: what acts on recordings."""

COMMANDS: dict[str, Command | dict[str, Command]] = {
    "launch": Command(
        "radio_emulator.tools.launch",
        "run a whole team as processes (emulator + one agent per robot) and report",
    ),
    "sim": Command(
        "radio_emulator.evaluation.sim_cli", "run the evaluation in one process and report"
    ),
    "sweep": Command(
        "radio_emulator.sweep.cli",
        "run a study (a grid of sim settings and seeds) locally or on a Dask cluster",
    ),
    "agent": Command("rfloc_agent.cli", "run one robot's agent (the rfloc-agent process)"),
    "emulator": Command(
        "radio_emulator.emulator.cli", "run the radio emulator (the radio-emulator process)"
    ),
    "view": Command("radio_emulator.tools.view_cli", "serve a Foxglove live view of a team"),
    "animate": Command("radio_emulator.tools.animate", "render a run or recording as a video"),
    "recording": RECORDING,
    "ros2": Command(
        "radio_emulator.tools.ros2_cli", "publish a running team as ROS 2 topics (rmw_zenoh)"
    ),
    "certs": Command("rfloc_agent.net.certs_cli", "make a team's mTLS certificates and ACL"),
    "calibrate": Command(
        "radio_emulator.tools.calibrate",
        "fit per-robot range offsets from a session of known positions",
    ),
    "kernels": Command(
        "radio_emulator.tools.kernels_cli", "build, inspect or clean the native kernels"
    ),
}
"""Every command, in the order ``rfloc --help`` lists them."""


def _usage(prog: str, table: dict[str, Command | dict[str, Command]]) -> str:
    width = max(len(name) for name in table) + 2
    lines = [f"usage: {prog} <command> [options]", "", "commands:"]
    for name, entry in table.items():
        summary = (
            entry.summary
            if isinstance(entry, Command)
            else f"work with recordings: {', '.join(entry)}"
        )
        lines.append(f"  {name.ljust(width)}{summary}")
    lines += ["", f"'{prog} <command> --help' lists a command's options; '{prog} --version'."]
    return "\n".join(lines)


LEGACY_SCRIPTS: dict[str, tuple[str, ...]] = {
    "rfloc-sim": ("sim",),
    "rfloc-launch": ("launch",),
    "rfloc-certs": ("certs",),
    "rfloc-record": ("recording", "record"),
    "rfloc-report": ("recording", "report"),
    "rfloc-replay": ("recording", "replay"),
    "rfloc-bag": ("recording", "to-ros2"),
    "rfloc-view": ("view",),
    "rfloc-animate": ("animate",),
    "rfloc-kernels": ("kernels",),
}
"""The scripts of the tools before ``rfloc <command>``: still installed, each runs its command
after a one-line notice on stderr. ``rfloc-agent`` and ``radio-emulator`` are not among them:
they are the process names of a deployment."""


def legacy(argv: Sequence[str] | None = None, script: str | None = None) -> int:
    """Run an old script (:data:`LEGACY_SCRIPTS`, named by ``script``, default the running
    program's name) as its ``rfloc`` command, after saying so on stderr."""
    name = script or os.path.basename(sys.argv[0])
    words = LEGACY_SCRIPTS.get(name)
    if words is None:
        print(f"rfloc: {name!r} is not a script of rfloc's; run 'rfloc --help'", file=sys.stderr)
        return 2
    new = " ".join(("rfloc", *words))
    print(f"{name}: deprecated, use '{new}' (the same options)", file=sys.stderr)
    return main([*words, *(sys.argv[1:] if argv is None else argv)])


def version() -> str:
    """The installed rfloc's version (the package's metadata)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("rfloc")
    except PackageNotFoundError:  # a source tree on sys.path, not installed
        return "unknown (not installed)"


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``rfloc <command> ...``; exit status of the command, 2 for an unknown command.

    A reader that closes the output early (``rfloc sim --help | head -1``) ends the command
    with status 1 and nothing on stderr, as a closed pipe ends any Unix tool."""
    try:
        status = _dispatch(list(sys.argv[1:] if argv is None else argv))
    except SystemExit:  # argparse's --help and usage errors
        if not _flushed():
            raise SystemExit(1) from None
        raise
    except BrokenPipeError:
        if _flushed():
            raise  # not the output's reader: a socket's or a child's pipe
        return 1
    return status if _flushed() else 1


def _flushed() -> bool:
    """Flush the output here, not at the interpreter's exit; False, and the rest of the output
    sent nowhere, when its reader has gone."""
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return False
    return True


def _dispatch(args: list[str]) -> int:
    prog = "rfloc"
    table: dict[str, Command | dict[str, Command]] = COMMANDS
    if args[:1] in (["--version"], ["-V"]):
        print(f"rfloc {version()}")
        return 0
    while True:
        if not args or args[0] in ("-h", "--help"):
            print(_usage(prog, table))
            return 0 if args else 2
        name, args = args[0], args[1:]
        entry = table.get(name)
        if entry is None:
            print(_usage(prog, table), file=sys.stderr)
            print(f"\n{prog}: unknown command {name!r}", file=sys.stderr)
            return 2
        prog = f"{prog} {name}"
        if isinstance(entry, Command):
            return entry.run(prog, args)
        table = dict(entry)


if __name__ == "__main__":
    sys.exit(main())
