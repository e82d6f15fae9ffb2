"""Range offsets, calibrated: the offsets file (``rfloc_agent/calibration.py``), the fit of
``rfloc calibrate`` (``radio_emulator/tools/calibrate.py``) and their use by the agents."""

from __future__ import annotations

import numpy as np
import pytest

from radio_emulator.tools.calibrate import calibrate
from radio_emulator.tools.calibrate import main as calibrate_main
from radio_emulator.world.ranges import read_ranges
from radio_emulator.world.trajectory import Trajectory
from rfloc_agent.calibration import OffsetsFileError, read_range_offsets, write_range_offsets
from rfloc_agent.estimator.core import AgentCore
from rfloc_agent.estimator.profiles import AgentConfig, profile_ranging

OFFSETS = {1: 0.17, 2: 0.12, 3: 0.27, 4: 0.62, 5: 0.19}


def test_an_offsets_file_round_trips(tmp_path):
    path = write_range_offsets(tmp_path / "o.csv", OFFSETS, ("from a test",))
    assert path.read_text().startswith("# from a test\nrobot,offset_m\n1,0.1700\n")
    assert read_range_offsets(path) == tuple(sorted(OFFSETS.items()))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file"),
        ("robot,offset\n1,0.1\n", ":1: header must be 'robot,offset_m'"),
        ("# c\nrobot,offset_m\nx,0.1\n", ":3: field 'robot': not an integer: 'x'"),
        ("robot,offset_m\n1,abc\n", ":2: field 'offset_m': must be a number"),
        ("robot,offset_m\n1,50\n", ":2: field 'offset_m': must be a number within"),
        ("robot,offset_m\n1,0.1\n1,0.2\n", ":3: field 'robot': robot 1 given twice"),
        ("robot,offset_m\n1,0.1,7\n", ":2: expected 2 fields, got 3"),
    ],
)
def test_a_bad_offsets_file_names_the_line_and_field(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(OffsetsFileError, match=message.replace("(", r"\(")) as err:
        read_range_offsets(path)
    assert str(path) in str(err.value)
    with pytest.raises(OffsetsFileError, match="cannot open"):
        read_range_offsets(tmp_path / "missing.csv")


def static_session(tmp_path, noise_m=0.02, outliers=0):
    """Five static robots whose ranges read ``d + o_i + o_j`` (+ noise, + some long NLOS
    readings)."""
    rng = np.random.default_rng(1)
    ids = tuple(OFFSETS)
    p = rng.uniform(0, 6, (len(ids), 2))
    truth = Trajectory(ids, np.array([0.0, 30.0]), np.stack([p, p]))
    lines = ["t,i,j,range_m"]
    t = 0.0
    for _ in range(40):
        for a in range(len(ids)):
            for b in range(a + 1, len(ids)):
                d = np.hypot(*(p[a] - p[b])) + OFFSETS[ids[a]] + OFFSETS[ids[b]]
                d += rng.normal(0, noise_m)
                lines.append(f"{t:.4f},{ids[a]},{ids[b]},{d:.3f}")
                t += 0.05
    for k in range(outliers):
        lines.append(f"{t + k * 0.01:.4f},1,2,{np.hypot(*(p[0] - p[1])) + 2.5:.3f}")
    path = tmp_path / "ranges.csv"
    path.write_text("\n".join(lines) + "\n")
    return truth, read_ranges(path, ids, (0.0, 30.0))


def test_calibration_recovers_the_offsets_and_leaves_out_nlos_readings(tmp_path):
    truth, ranges = static_session(tmp_path, outliers=30)
    result = calibrate(truth, ranges)
    for rid, o in OFFSETS.items():
        assert result.offsets_m[rid] == pytest.approx(o, abs=0.01)
    assert result.left_out >= 30 and result.spread_m == pytest.approx(0.02, rel=0.3)


def test_calibration_refuses_a_session_that_cannot_determine_every_offset(tmp_path):
    ids = (1, 2)
    truth = Trajectory(ids, np.array([0.0, 9.0]), np.zeros((2, 2, 2)) + [[0, 0], [3, 0]])
    path = tmp_path / "r.csv"
    path.write_text("t,i,j,range_m\n1.0,1,2,3.3\n")
    with pytest.raises(ValueError, match="do not determine every robot's offset"):
        calibrate(truth, read_ranges(path, ids, (0.0, 9.0)))


def test_the_calibrate_command_writes_the_file_the_agents_load(tmp_path, capsys):
    out = tmp_path / "offsets.csv"
    assert calibrate_main(["--scenario", "tiers4-static", "--out", str(out)]) == 0
    offsets = dict(read_range_offsets(out))
    assert sorted(offsets) == [1, 2, 3, 4, 5, 6, 7]
    assert all(0.0 < o < 0.5 for o in offsets.values())  # test 1 reads long: +0.15..+0.70
    assert "offsets:" in capsys.readouterr().out
    with pytest.raises(SystemExit):  # a truth without its ranges
        calibrate_main(["--trajectory", str(out), "--out", str(out)])
    bad = tmp_path / "bad.csv"
    bad.write_text("t,robot,x,y\n0,1,0,0\n")
    assert calibrate_main(["--trajectory", str(bad), "--ranges", str(bad), "--out", str(out)]) == 2
    assert str(bad) in capsys.readouterr().err


def test_agents_subtract_both_ends_calibrated_offsets_from_each_link(tmp_path):
    config = AgentConfig(
        profile="improved",
        ranging=profile_ranging("improved", tof_bias_m=0.05),
        range_offsets_m=((1, 0.2), (3, 0.4)),
    )
    core = AgentCore(1, (1, 2, 3), config)
    np.testing.assert_allclose(core.links.bias_m, [0.05 + 0.2, 0.05 + 0.2 + 0.4])
    core.start_slot(0, 0.0)
    core.on_range(3, 5.65, None)  # reads 0.65 m long: the link's distance is 5.0 m
    assert core.links.x[1, 0] == pytest.approx(5.0)
    with pytest.raises(ValueError, match="names a robot twice"):
        AgentConfig(range_offsets_m=((1, 0.1), (1, 0.2)))
