"""``rfloc-animate``: a simulated run's animation has one frame per shown slot, and a frame as a
PNG; bad options and a run with nothing to show say so."""

from __future__ import annotations

import pytest
from PIL import Image

from radio_emulator.tools import animate

DURATION_S = 12.0
EVERY = 40


def test_an_animation_of_a_simulated_run(tmp_path, capsys):
    gif, png = tmp_path / "run.gif", tmp_path / "frame.png"
    argv = ["--simulate", "paper", "--duration", str(DURATION_S), "--every", str(EVERY)]
    assert animate.main([*argv, str(gif), "--frame-png", str(png)]) == 0
    out = capsys.readouterr().out
    frames = int(out.split("(")[-1].split()[0])
    with Image.open(gif) as image:
        assert image.n_frames == frames > 0
    # slots 0, 40, ... with a placed estimate: at most one frame per 40 slots
    assert frames <= round(DURATION_S / 0.05) // EVERY
    with Image.open(png) as image:
        assert image.size[0] > 300


def test_bad_options_and_nothing_to_show(tmp_path, capsys):
    out = str(tmp_path / "x.gif")
    with pytest.raises(SystemExit) as bad:  # refused by the parser (tests/architecture)
        animate.main(["--simulate", "paper", out, "--every", "0"])
    assert bad.value.code == 2
    assert animate.main(["--simulate", "paper", "--duration", "0.1", out]) == 1
    assert "no estimate to show" in capsys.readouterr().out
