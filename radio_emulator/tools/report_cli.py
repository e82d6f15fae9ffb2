"""``rfloc-report``: the report of one or more recorded runs (``docs/design.md`` §6.1).

Computes, from recordings alone (``rfloc-record``, ``rfloc-launch --record``), the same table,
JSON report and figures as the emulator and ``rfloc-launch`` give live: the estimates and the
truth are read back from each file and scored as the emulator scores them. Wall-clock fields
are the recorded runs' own (first to final clock), which the live report measures around the
whole process.

Exit codes: 0; 1 if a file holds no scoreable estimate; 2 for a missing or unreadable file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rfloc_agent.argtypes import output_dir, output_file


def build_parser(prog: str = "rfloc-report") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Score recorded runs (MCAP files of rfloc recording record) into the report "
        "and figures.",
    )
    parser.add_argument("recordings", type=Path, nargs="+", help="MCAP files, one per run")
    parser.add_argument("--report-json", type=output_file(), help="write the report (JSON) here")
    parser.add_argument("--plots", type=output_dir, help="write the figures into this folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None, prog: str = "rfloc-report") -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        import mcap  # noqa: F401  (the reader)

        from radio_emulator.tools.recording import RecordingError, read_recording, score_recording
    except ImportError as exc:
        print(
            f"{prog}: error: {exc.name} is not installed: pip install 'rfloc[view]'",
            file=sys.stderr,
        )
        return 2
    from tqdm import tqdm

    from radio_emulator.evaluation.report import build_report, present

    results, params = [], []
    show = not args.no_progress and sys.stderr.isatty() and len(args.recordings) > 1
    try:
        for path in tqdm(args.recordings, unit="recording", desc="scoring", disable=not show):
            result, p = score_recording(read_recording(path))
            if result.estimates == 0:
                print(f"{prog}: error: {path}: no estimate to score", file=sys.stderr)
                return 1
            results.append(result)
            params.append(p)
    except RecordingError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    first = params[0]
    report = build_report(
        results,
        scenario=first["scenario"],
        profile=first["profile"],
        warmup_s=first["warmup_s"],
        wall_s=sum(r.wall_s for r in results),
        config=first["config"],
    )
    present(report, results, args.report_json, args.plots)
    return 0


if __name__ == "__main__":
    sys.exit(main())
