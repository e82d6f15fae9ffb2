"""A simulated run written as ``rfloc-record`` would have heard it, for the tests of
recordings, replays and bags (no network)."""

from __future__ import annotations

from radio_emulator.evaluation.runs import RunRecorder, RunResult
from radio_emulator.evaluation.simulation import Simulation
from radio_emulator.tools.recording import RecordingWriter
from radio_emulator.world.scenarios import build_runs
from radio_emulator.world.spec import RunSpec
from rfloc_agent.wire import protocol
from rfloc_agent.wire.messages import RunInfo


def record_simulation(
    path,
    keys: protocol.Keys,
    run: int,
    seed: int,
    duration_s: float = 20.0,
    config: dict | None = None,
    slots: int | None = None,
) -> tuple[RunResult, RunSpec]:
    """Simulate the paper scenario's first run and record it into ``path`` under ``keys``:
    the run's description (message and metadata), the emulator's token, and every slot's truth
    and estimates (the first ``slots`` slots, default all). Returns the simulator's own result
    and the run's spec."""
    spec = build_runs("paper", 1, duration_s, seed)[0]
    sim = Simulation(spec)
    live = RunRecorder(spec, sim.medium.truth_m)
    writer = RecordingWriter(path, keys.prefix)
    info = RunInfo("paper", spec.label, seed, duration_s, spec.slot_s, 10.0, config or {}, run=run)
    writer.write(keys.run_info, protocol.encode(info))
    writer.write_run_info(info)
    writer.write_token(keys.emulator_token(run), alive=True)
    for k in range(spec.slots if slots is None else slots):
        writer.advance(k * spec.slot_s)
        writer.write(keys.truth, protocol.encode(sim.medium.truth(k), run))
        for est in sim.step(k):  # of slot k - 1, published after clock(k)
            live.add(est)
            writer.write(keys.estimate(est.src), protocol.encode(est, run))
    if slots is None:
        writer.advance(spec.slots * spec.slot_s)
        for est in sim.finish():
            live.add(est)
            writer.write(keys.estimate(est.src), protocol.encode(est, run))
    writer.close()
    return live.result(spec.slots, 0.0), spec
