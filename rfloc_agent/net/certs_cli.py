"""``rfloc-certs``: a team's certificates (CA, emulator, one per robot, viewers) and its
router's access control, for mutual TLS on a LAN (``deploy/README.md``).

Run again with the same folder to renew the certificates under the same CA (the robots keep
trusting it); ``--new-ca`` starts a new CA (every computer then needs the new files).

Exit codes: 0 on success; 2 on bad options.
"""

from __future__ import annotations

import argparse
import sys

from rfloc_agent.argtypes import description, int_at_least, output_dir
from rfloc_agent.net.security import (
    DEFAULT_DAYS,
    READ_ONLY,
    RECORDER,
    create_team_certificates,
)
from rfloc_agent.net.transport import add_team_arguments
from rfloc_agent.wire import protocol


def robot_ids(text: str) -> list[int]:
    """Robot ids from ``1,2,5`` or ``1-5`` (or both: ``1-3,7``)."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        low, dash, high = part.partition("-")
        try:
            ids = range(int(low), int(high) + 1) if dash else [int(part)]
        except ValueError:
            raise argparse.ArgumentTypeError(f"bad robot ids {text!r}: use 1,2,5 or 1-5") from None
        out += ids
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"bad robot ids {text!r}")
    return out


def build_parser(prog: str = "rfloc-certs") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=description(__doc__))
    parser.add_argument("folder", type=output_dir, help="folder of the team's certificates")
    parser.add_argument("--robots", type=robot_ids, required=True, help="robot ids: 1,2,5 or 1-5")
    parser.add_argument(
        "--address",
        action="append",
        required=True,
        help="an IP address or host name the robots dial to reach the emulator (repeatable); "
        "127.0.0.1 for a team on one machine",
    )
    parser.add_argument(
        "--viewer",
        action="append",
        default=None,
        help="name of a read-only client's certificate (repeatable; default "
        f"{', '.join(READ_ONLY)}: the viewer's and the ROS 2 face's): may hear the estimates, "
        "the truth and the run's description",
    )
    parser.add_argument(
        "--recorder",
        action="append",
        default=None,
        help=f"name of a recorder's certificate (repeatable; default {RECORDER}): may hear "
        "every message of the team, put none",
    )
    parser.add_argument(
        "--days",
        type=int_at_least(1),
        default=DEFAULT_DAYS,
        help="lifetime of the certificates [days]",
    )
    parser.add_argument("--new-ca", action="store_true", help="make a new CA even if one exists")
    add_team_arguments(parser)
    return parser


def main(argv: list[str] | None = None, prog: str = "rfloc-certs") -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        keys = protocol.Keys.for_team(args.team, args.prefix)
        written = create_team_certificates(
            args.folder,
            args.robots,
            args.address,
            keys,
            days=args.days,
            viewers=tuple(args.viewer or READ_ONLY),
            new_ca=args.new_ca,
            recorders=tuple(args.recorder or (RECORDER,)),
        )
    except (ValueError, OSError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    print(f"{len(written)} files in {args.folder.resolve()} (team {keys.prefix}):")
    for path in written:
        print(f"  {path.name}")
    print(
        "emulator: radio-emulator --tls-dir DIR ...; robot i: rfloc-agent --robot-id i "
        "--tls-dir DIR ...\ncopy to each robot only ca.pem and its own robot-<id>.pem/.key; "
        "keep ca.key off the robots"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
