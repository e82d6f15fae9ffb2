"""Recordings without a network (``radio_emulator/tools/recording.py``): a simulated run written
with
the writer and read back with the ``mcap`` package scores exactly as the simulator scored it;
what is not a recording is refused with the file's name."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import recordings

from radio_emulator.tools.recording import (
    RecordingError,
    RecordingWriter,
    read_recording,
    schema_name,
    score_recording,
)
from rfloc_agent.wire import protocol

KEYS = protocol.Keys("rfloc/test")
RUN = 0x1234_5678_9ABC_DEF0
DURATION_S = 20.0


def record_simulation(path, slots_recorded=None):
    """A 20-s simulated run, seed 3; the simulator's own result and the spec."""
    return recordings.record_simulation(
        path, KEYS, RUN, 3, DURATION_S, {"delivery": 0.94}, slots_recorded
    )


def test_a_recorded_simulation_scores_as_the_simulator(tmp_path):
    path = tmp_path / "sim.mcap"
    live, spec = record_simulation(path)
    rec = read_recording(path)
    assert rec.info.run == RUN and rec.info.config == {"delivery": 0.94}
    assert len(rec.truth) == spec.slots and rec.undecodable == 0
    assert rec.end_ns - rec.start_ns == round(spec.slots * spec.slot_s * 1e9)  # the final clock
    result, params = score_recording(rec)
    assert params == {
        "scenario": "paper",
        "profile": "improved",
        "warmup_s": 10.0,
        "config": {"delivery": 0.94},
    }
    assert result.estimates == live.estimates > 0
    for name in ("error_m", "mahalanobis2", "paper_error_m", "crb_m2", "slot"):
        np.testing.assert_array_equal(getattr(result.samples, name), getattr(live.samples, name))
    assert result.all_links_measured_s == live.all_links_measured_s


def test_schema_names_follow_the_keys():
    assert schema_name(KEYS.clock, KEYS.prefix) == "rfloc.clock"
    assert schema_name(KEYS.tx(3), KEYS.prefix) == "rfloc.row"
    assert schema_name(KEYS.rx(3), KEYS.prefix) == "rfloc.rx_frame"
    assert schema_name(KEYS.estimate(3), KEYS.prefix) == "rfloc.estimate"
    assert schema_name(KEYS.run_info, KEYS.prefix) == "rfloc.run_info"
    assert schema_name(f"{KEYS.prefix}/other/thing", KEYS.prefix) == "rfloc.unknown"


def test_a_recording_without_every_slots_truth_is_refused(tmp_path):
    path = tmp_path / "short.mcap"
    record_simulation(path, slots_recorded=100)
    with pytest.raises(RecordingError, match=r"short\.mcap: no truth for 300 of 400 slots"):
        score_recording(read_recording(path))


def test_files_that_are_not_recordings_are_named(tmp_path):
    plain = tmp_path / "plain.mcap"
    writer = RecordingWriter(plain, KEYS.prefix)  # an MCAP file, but no run in it
    writer.write(KEYS.clock, b"\x80")
    writer.close()
    with pytest.raises(RecordingError, match=r"plain\.mcap: no rfloc\.run metadata"):
        read_recording(plain)
    text = tmp_path / "text.mcap"
    text.write_text(json.dumps({"not": "mcap"}))
    with pytest.raises(RecordingError, match=r"text\.mcap: not a readable MCAP file"):
        read_recording(text)
    with pytest.raises(RecordingError, match=r"absent\.mcap: cannot read"):
        read_recording(tmp_path / "absent.mcap")


@pytest.mark.parametrize(
    ("module", "argv", "missing"),
    [
        ("radio_emulator.tools.record_cli", ["x.mcap"], "foxglove"),
        ("radio_emulator.tools.view_cli", [], "foxglove"),
        ("radio_emulator.tools.report_cli", ["x.mcap"], "mcap"),
        ("radio_emulator.tools.replay_cli", ["x.mcap"], "mcap"),
        ("radio_emulator.tools.ros2_bag", ["x.mcap", "bag"], "mcap"),
    ],
)
def test_a_missing_extra_is_said(module, argv, missing, monkeypatch, capsys):
    """Without the 'view' (or 'ros2') extra each command says what to install and exits 2."""
    import importlib

    monkeypatch.setitem(sys.modules, missing, None)  # import of it raises ImportError
    assert importlib.import_module(module).main(argv) == 2
    err = capsys.readouterr().err
    assert "is not installed: pip install 'rfloc[" in err, err


def test_the_recorder_hears_everything_with_its_certificate_and_falls_back_to_the_viewers(
    tmp_path, caplog
):
    """Under TLS: the folder's ``recorder`` certificate, subscribed to every key; a folder
    without one (made before there were recorder certificates): the viewer's, said, and only
    the keys the viewer may hear (a wider subscription would be denied)."""
    import argparse

    from radio_emulator.tools.record_cli import certificate_of, heard_keys

    assert certificate_of(argparse.Namespace(tls_dir=None)) is None
    assert heard_keys(KEYS, None) == ["rfloc/test/**"]
    (tmp_path / "recorder.pem").write_text("")
    assert certificate_of(argparse.Namespace(tls_dir=tmp_path)) == "recorder"
    assert heard_keys(KEYS, "recorder") == ["rfloc/test/**"]
    (tmp_path / "recorder.pem").unlink()
    assert certificate_of(argparse.Namespace(tls_dir=tmp_path)) == "viewer"
    assert "no recorder certificate" in caplog.text
    assert heard_keys(KEYS, "viewer") == [KEYS.estimate("*"), KEYS.truth, KEYS.run_info]
