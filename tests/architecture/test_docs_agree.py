"""The numbers the guides repeat agree with the code (issue 37): the emulator's join timeout,
the agent's claim wait, the team sizes a run can score; and the shipped systemd units are
valid units for the installed commands (``systemd-analyze verify``)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from radio_emulator.emulator.cli import JOIN_TIMEOUT_S
from rfloc_agent.runtime import CLAIM_WAIT_S

ROOT = Path(__file__).resolve().parents[2]
GUIDES = [ROOT / "README.md", ROOT / "deploy" / "README.md", ROOT / "docs" / "design.md"]
VERIFY_TIMEOUT_S = 60.0


def _seconds_near(option: str) -> list[tuple[str, float]]:
    """Every ``N s`` within 40 characters of ``option`` in the guides: (where, N)."""
    found = []
    for path in GUIDES:
        text = path.read_text(encoding="utf-8")
        for match in re.finditer(re.escape(option), text):
            window = text[max(0, match.start() - 40) : match.end() + 40]
            for number in re.findall(r"(\d+(?:\.\d+)?) s\b", window):
                line = text.count("\n", 0, match.start()) + 1
                found.append((f"{path.relative_to(ROOT)}:{line}", float(number)))
    return found


@pytest.mark.parametrize(
    ("option", "value"), [("--join-timeout-s", JOIN_TIMEOUT_S), ("--claim-wait-s", CLAIM_WAIT_S)]
)
def test_the_guides_give_the_codes_default(option, value):
    said = _seconds_near(option)
    assert said, f"no guide gives {option}'s default"
    assert all(n == value for _, n in said), [w for w, n in said if n != value]


def test_the_guides_give_the_team_sizes_a_run_scores():
    from rfloc_agent.estimator.profiles import AgentConfig

    smallest = AgentConfig().min_robots
    for path in (ROOT / "README.md", ROOT / "docs" / "design.md"):
        sizes = re.findall(r"(\d+)\u201320\b", path.read_text(encoding="utf-8").split("\n\n")[1])
        assert sizes == [str(smallest)], (path.name, sizes)


@pytest.mark.parametrize("unit", ["radio-emulator.service", "rfloc-agent@.service"])
def test_the_systemd_units_verify(unit, tmp_path):
    analyze = shutil.which("systemd-analyze")
    assert analyze, "systemd-analyze is needed to check deploy/systemd (Linux with systemd)"
    text = (ROOT / "deploy" / "systemd" / unit).read_text(encoding="utf-8")
    # the installed commands stand in for /opt/rfloc's
    text = text.replace("/opt/rfloc/.venv/bin/", str(Path(sys.executable).parent) + "/")
    path = tmp_path / unit.replace("@.", "@3.")
    path.write_text(text, encoding="utf-8")
    done = subprocess.run(
        [analyze, "verify", "--man=no", str(path)],
        capture_output=True,
        text=True,
        timeout=VERIFY_TIMEOUT_S,
    )
    assert done.returncode == 0 and done.stderr.strip() == "", done.stderr
    assert "StateDirectory=rfloc" in text or "WorkingDirectory" not in text
    assert "CacheDirectory=rfloc" in text and "XDG_CACHE_HOME=/var/cache" in text
