"""Saving one run's scores to a file and reading them back (the launcher merges runs this way).

Format: a ``.npz`` with the :class:`Samples` arrays, plus a JSON string ``meta`` with the run's
slots, estimates, wall time, all-links time and the Fig. 4 snapshot.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from radio_emulator.evaluation.runs import RunResult
from radio_emulator.evaluation.scoring import Samples
from radio_emulator.world.spec import RunSpec
from rfloc_agent.wire.messages import Estimate


def save_run(result: RunResult, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta: dict = {
        "slots": result.slots,
        "estimates": result.estimates,
        "wall_s": result.wall_s,
        "all_links_measured_s": result.all_links_measured_s,
        "snapshot": None,
    }
    if result.snapshot is not None:
        est, truth = result.snapshot
        meta["snapshot"] = {
            "src": est.src,
            "slot": est.slot,
            "t": est.t,
            "ids": list(est.ids),
            "pos_m": est.pos_m.tolist(),
            "cov_m2": est.cov_m2.tolist(),
            "profile": est.profile,
            "truth_m": np.asarray(truth).tolist(),
        }
    arrays = {name: getattr(result.samples, name) for name in Samples.__dataclass_fields__}
    with path.open("wb") as handle:
        np.savez(handle, meta=np.array(json.dumps(meta)), **arrays)
    return path


def load_run(path: str | Path, spec: RunSpec) -> RunResult:
    with np.load(Path(path), allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        samples = Samples(**{name: data[name] for name in Samples.__dataclass_fields__})
    snapshot = None
    if meta["snapshot"] is not None:
        s = meta["snapshot"]
        est = Estimate(
            s["src"],
            s["slot"],
            s["t"],
            tuple(s["ids"]),
            np.array(s["pos_m"]),
            np.array(s["cov_m2"]),
            s["profile"],
        )
        snapshot = (est, np.array(s["truth_m"]))
    return RunResult(
        spec=spec,
        samples=samples,
        slots=meta["slots"],
        estimates=meta["estimates"],
        wall_s=meta["wall_s"],
        snapshot=snapshot,
        all_links_measured_s=meta["all_links_measured_s"],
    )
