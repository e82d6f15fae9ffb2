"""Recording a run (``rfloc-record``) and scoring it (``rfloc-report``): the file, read with the
``mcap`` package independently of the writer, holds every message published on every key; its
time span is the run's virtual duration; the report from the recording alone equals the live
one; and the run with a recorder attached is the simulator's (docs/design.md §6.1)."""

from __future__ import annotations

import json
from collections import Counter

import pytest
from mcap.reader import make_reader
from reference import ROBOTS, assert_same_estimates, assert_same_report, in_process
from teams import PROCESS_TIMEOUT_S, ROOT, prepare, unique_prefix

from radio_emulator.tools import report_cli
from radio_emulator.tools.harness import AgentOptions, EmulatorOptions, Team
from radio_emulator.tools.recording import RecordingError, read_recording, score_recording
from rfloc_agent.wire import protocol
from rfloc_agent.wire.tdma import SLOT_S, Schedule


def test_a_recorded_run_holds_every_message_and_scores_as_the_live_run(tmp_path, capsys):
    duration, seed = 60.0, 4
    live, recording = tmp_path / "live.json", tmp_path / "run.mcap"
    emulator = EmulatorOptions(
        scenario="paper", duration_s=duration, seed=seed, extra=("--report-json", str(live))
    )
    agents = [AgentOptions(rid, seed=seed) for rid in ROBOTS]
    prepare()
    with Team(
        tmp_path / "team", emulator, agents, prefix=unique_prefix(), cwd=ROOT, recording=recording
    ) as team:
        done = team.wait(PROCESS_TIMEOUT_S)
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    keys = protocol.Keys(team.prefix)
    slots = round(duration / SLOT_S)

    # read independently of the writer: every message published, on its key
    with recording.open("rb") as f:
        reader = make_reader(f)
        counts, times = Counter(), []
        for _, channel, message in reader.iter_messages():
            counts[channel.topic] += 1
            times.append(message.log_time)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert counts[keys.clock] == slots + 1  # clock(0) .. the final clock(slots)
    assert counts[keys.truth] == slots
    assert counts[keys.run_info] == 1
    owners = Counter(Schedule(ROBOTS).owner(k) for k in range(slots))
    for rid in ROBOTS:
        assert counts[keys.estimate(rid)] == slots, rid  # one a slot, "alone" ones included
        assert counts[keys.tx(rid)] == owners[rid], rid
    relayed = sum(counts[keys.rx(rid)] for rid in ROBOTS)
    assert relayed == done.emulator_stats["relayed"]
    assert (max(times) - min(times)) == round(duration * 1e9)  # the run's virtual span
    run = metadata["rfloc.run"]
    assert run["run"] == done.emulator_stats["run"] and run["scenario"] == "paper"
    assert int(run["seed"]) == seed and "eclipse-zenoh" in json.loads(run["config"])["versions"]

    # the run with a recorder attached is the simulator's
    rec = read_recording(recording)
    assert_same_estimates(
        {(e.src, e.slot): e for e in rec.estimates}, in_process(duration, seed), slots
    )
    # the live view's scenes came too, though the lockstep team outran their building: one
    # per slot of the truth and the figures, one per estimate placed among team mates
    assert counts["/truth"] == slots and counts["/rfloc/figures"] == slots
    for rid in ROBOTS:
        placed = sum(1 for e in rec.estimates if e.src == rid and len(e.ids) > 1)
        assert placed > slots // 2 and counts[f"/robot_{rid}/estimate"] == placed, rid
    assert counts["/tf"] == sum(counts[f"/robot_{rid}/estimate"] for rid in ROBOTS)

    # the report from the recording alone equals the live one
    from_recording = tmp_path / "from-recording.json"
    assert report_cli.main([str(recording), "--report-json", str(from_recording)]) == 0
    assert "median" in capsys.readouterr().out  # the table
    assert_same_report(json.loads(live.read_text()), json.loads(from_recording.read_text()))


def test_a_realtime_recording_with_the_live_views_scenes(tmp_path):
    """``rfloc-record``: the raw messages and the live view's channels in one file, at the
    slots' virtual times, for a realtime run."""
    duration, seed = 10.0, 2
    recording = tmp_path / "scenes.mcap"
    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=seed, mode="realtime")
    agents = [AgentOptions(rid, seed=seed, range_timeout_s=0.03) for rid in ROBOTS]
    prepare()
    with Team(
        tmp_path / "team", emulator, agents, prefix=unique_prefix(), cwd=ROOT, start_agents=False
    ) as team:
        team.start_recorder(recording, scenes=True)
        team.start_agents()
        done = team.wait(PROCESS_TIMEOUT_S)
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    slots = round(duration / SLOT_S)
    with recording.open("rb") as f:
        reader = make_reader(f)
        schemas, counts = {}, Counter()
        for schema, channel, _ in reader.iter_messages():
            schemas[channel.topic] = schema.name
            counts[channel.topic] += 1
    assert schemas["/truth"] == "foxglove.SceneUpdate" and counts["/truth"] == slots
    assert schemas["/tf"] == "foxglove.FrameTransforms"
    for rid in ROBOTS:
        assert schemas[f"/robot_{rid}/estimate"] == "foxglove.SceneUpdate"
        assert counts[f"/robot_{rid}/estimate"] > slots // 2, rid
    assert counts["/rfloc/figures"] == slots
    assert score_recording(read_recording(recording))[0].estimates > 0  # raw messages too


def test_a_file_that_is_not_a_recording_is_named(tmp_path, capsys):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not an mcap file\n")
    with pytest.raises(RecordingError, match=r"notes\.mcap"):
        read_recording(bad)
    assert report_cli.main([str(tmp_path / "missing.mcap")]) == 2
    assert "missing.mcap: cannot read" in capsys.readouterr().err


def test_an_unreachable_team_is_said_by_the_recorder_and_the_viewer(tmp_path, caplog):
    from radio_emulator.tools import record_cli, view_cli
    from radio_emulator.tools.harness import free_port

    nowhere = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    common = ["--connect", nowhere, "--connect-timeout-s", "2"]
    assert record_cli.main([str(tmp_path / "r.mcap"), *common, "--no-progress"]) == 1
    assert view_cli.main([*common, "--port", "0"]) == 1
    said = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert said == [f"no team's router reachable at {nowhere} within 2 s"] * 2
