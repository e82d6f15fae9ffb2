"""``--markdown [FILE]`` for every benchmark: its output, dated, as a section of
``docs/benchmarks.md``.

Each benchmark ends with::

    if __name__ == "__main__":
        sys.exit(to_markdown.main(main))

``python benchmarks/bench_sim.py --markdown`` then runs the benchmark as usual, printing as
usual, and afterwards writes what it printed into the section of that benchmark
(``## bench_sim``) of ``docs/benchmarks.md`` (or ``FILE``), replacing the section's previous
content and leaving every other section as it was: the command, the date, the commit, the
machine, the exit status and the output. Measurements live there and nowhere else.
"""

from __future__ import annotations

import datetime
import io
import os
import platform
import re
import subprocess
import sys
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "docs" / "benchmarks.md"
HEADER = """# Benchmarks

What the benchmarks under `benchmarks/` measured, one section per benchmark, each written by
the benchmark itself (`python benchmarks/<name>.py --markdown`) with its command, date, commit
and machine. A figure here belongs to its machine and its moment: machines of one kind differ
by 30-40 %, and one VM drifts within a day, so compare versions side by side in one run (the
benchmarks that compare do so). The README and `docs/design.md` quote no dated figure; they
point here.
"""


ARCHIVE = "## Earlier measurements\n"
"""The section of measurements written by hand before the benchmarks wrote their own."""


class _Tee(io.TextIOBase):
    """Writes to a stream and keeps a copy."""

    def __init__(self, stream: io.TextIOBase) -> None:
        self.stream = stream
        self.copy = io.StringIO()

    def write(self, text: str) -> int:
        self.copy.write(text)
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()


def _git(*args: str) -> str:
    try:
        return subprocess.run(
            ["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory_gb() -> str:
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        return f"{kb / 2**20:.0f} GB"
    except (OSError, ValueError, IndexError):
        return "? GB"


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "none"


def provenance() -> str:
    """Date, commit, machine and versions of this run, as one Markdown line."""
    commit = _git("rev-parse", "--short=10", "HEAD") or "unknown"
    if _git("status", "--porcelain", "--untracked-files=no"):
        commit += " + uncommitted changes"
    date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    versions = ", ".join(f"{p} {_version(p)}" for p in ("numpy", "numba", "eclipse-zenoh"))
    backend = "?"
    if "rfloc_agent.estimator.jit" in sys.modules:
        backend = sys.modules["rfloc_agent.estimator.jit"].kernel_backend()
    return (
        f"{date} · commit `{commit}` · {_cpu()}, {cores} cores, {_memory_gb()} · "
        f"Python {platform.python_version()}, {versions} · this process's kernels: {backend}"
    )


def write_section(path: Path, name: str, command: str, status: int, output: str) -> None:
    """Replace (or add) the section ``## name`` of the Markdown file ``path``."""
    text = path.read_text(encoding="utf-8") if path.is_file() else HEADER
    verdict = "exit 0" if status == 0 else f"exit {status} (a target missed)"
    section = (
        f"## {name}\n\n{provenance()} · {verdict}\n\n```\n$ {command}\n{output.rstrip()}\n```\n"
    )
    pattern = re.compile(rf"^## {re.escape(name)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _: section + "\n", text, count=1).rstrip() + "\n"
    elif ARCHIVE in text:  # the latest sections before the archive of hand-written ones
        head, tail = text.split(ARCHIVE, 1)
        text = head.rstrip() + "\n\n" + section + "\n" + ARCHIVE + tail
    else:
        text = text.rstrip() + "\n\n" + section
    path.write_text(text, encoding="utf-8")


def main(
    benchmark: Callable[[list[str]], int], argv: list[str] | None = None, name: str | None = None
) -> int:
    """Run ``benchmark`` with ``argv`` (default ``sys.argv[1:]``) less ``--markdown [FILE]``;
    with that option, write its output as its section of ``FILE`` (default
    ``docs/benchmarks.md``), ``## name`` (default the script's name; a script with a second
    table names its section after the script and the option, ``bench_real_ranges
    --variants``). Returns the benchmark's exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    target: Path | None = None
    if "--markdown" in args:
        k = args.index("--markdown")
        given = args[k + 1] if k + 1 < len(args) and not args[k + 1].startswith("-") else None
        target = Path(given) if given else DEFAULT
        del args[k : k + (2 if given else 1)]
    if target is None:
        return benchmark(args)
    tee = _Tee(sys.stdout)  # type: ignore[arg-type]
    saved, sys.stdout = sys.stdout, tee  # type: ignore[assignment]
    try:
        status = benchmark(args)
    finally:
        sys.stdout = saved
    name = name or Path(sys.argv[0]).stem
    script = name.split()[0]
    command = " ".join(["python", f"benchmarks/{script}.py", *args])
    write_section(target, name, command, status, tee.copy.getvalue())
    print(f"(written to {target}, section '{name}')")
    return status
