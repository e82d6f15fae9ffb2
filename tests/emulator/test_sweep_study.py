"""Study files (``radio_emulator/sweep/study.py``): the cells a study names are the
``rfloc sim`` command lines of every combination of its axes and seeds, and a bad study gets an
error naming the file and the key."""

from __future__ import annotations

import shlex
import textwrap
from pathlib import Path

import pytest

from radio_emulator.sweep.study import SEED_STRIDE, StudyError, changed, load_study

GOOD = """
[study]
name = "grid"
seeds = 2
figures = ["mean_error_m"]

[settings]
scenario = "paper"
duration = 5
runs = 1
mc-draws = 5

[axes]
delivery = [0.5, 1.0]
profile = ["paper", "improved"]

[quick]
seeds = [7]
axes = { delivery = [0.9] }
"""


SMALL = "[settings]\nruns = 1\nduration = 2\n"
"""Settings of cells cheap to check (rfloc sim's own checks build the runs)."""


def _write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def test_cells_are_every_combination_of_the_axes_with_every_seed(tmp_path):
    study = load_study(_write(tmp_path, GOOD))
    assert study.seeds == (0, SEED_STRIDE)
    assert len(study.cells) == 2 * 2 * 2
    first = study.cells[0]
    assert first.settings == (("delivery", 0.5), ("profile", "paper"), ("seed", 0))
    assert shlex.split(first.command) == [
        "rfloc", "sim", "--scenario", "paper", "--duration", "5", "--runs", "1",
        "--mc-draws", "5", "--delivery", "0.5", "--profile", "paper", "--seed", "0",
    ]  # fmt: skip
    # the first axis varies slowest, the seed fastest; every cell has a key of its own
    assert [c.settings for c in study.cells[:3]] == [
        (("delivery", 0.5), ("profile", "paper"), ("seed", 0)),
        (("delivery", 0.5), ("profile", "paper"), ("seed", SEED_STRIDE)),
        (("delivery", 0.5), ("profile", "improved"), ("seed", 0)),
    ]
    assert len({c.key for c in study.cells}) == len(study.cells)
    assert [c.index for c in study.cells] == list(range(len(study.cells)))
    # the same file gives the same keys
    assert [c.key for c in load_study(tmp_path / "study.toml").cells] == [
        c.key for c in study.cells
    ]


def test_quick_takes_the_quick_tables_values(tmp_path):
    study = load_study(_write(tmp_path, GOOD), quick=True)
    assert study.quick and study.seeds == (7,)
    assert study.axes == {"delivery": (0.9,), "profile": ("paper", "improved")}
    assert len(study.cells) == 2


def test_a_flag_is_given_by_true_and_a_file_is_relative_to_the_study(tmp_path):
    (tmp_path / "data").mkdir()
    truth = tmp_path / "data" / "truth.csv"
    truth.write_text("t,robot,x,y\n0,1,0,0\n0,2,3,0\n0,3,0,4\n1,1,0,0\n1,2,3,0\n1,3,0,4\n")
    study = load_study(
        _write(
            tmp_path,
            """
            [settings]
            trajectory = "data/truth.csv"
            warmup = 0
            """,
        )
    )
    (cell,) = study.cells
    assert cell.argv[:2] == ("--trajectory", str(truth.resolve()))
    assert study.name == "study"  # the file's name when the study names none


@pytest.mark.parametrize(
    ("text", "key", "says"),
    [
        ("[studdy]\nname = 'x'\n", "studdy", "unknown key"),
        ("[study]\nseed = 3\n", "study.seed", "unknown key"),
        ("[settings]\ndeliveryy = 0.5\n", "settings.deliveryy", "not an option of rfloc sim"),
        ("[settings]\nseed = 3\n", "settings.seed", "[study] seeds"),
        ("[settings]\njobs = 2\n", "settings.jobs", "one process"),
        ("[axes]\ndelivery = 0.5\n", "axes.delivery", "non-empty list"),
        ("[axes]\ndelivery = [0.5, 0.5]\n", "axes.delivery", "a value twice"),
        (f"{SMALL}[axes]\ndelivery = [0.5, 1.5]\n", "axes.delivery = 1.5", "must be in [0, 1]"),
        (f"{SMALL}[axes]\nprofile = ['paper', 'best']\n", "axes.profile = 'best'", "invalid"),
        ("[settings]\nduration = -1\n", "settings.duration", "must be > 0"),
        ("[settings]\ntrajectory = 'none.csv'\n", "settings.trajectory", "no such file"),
        ("[settings]\nno-progress = true\n", "settings.no-progress", "one process"),
        ("[settings]\nruns = [1]\n", "settings.runs", "a number or a string"),
        ("[study]\nseeds = 0\n", "study.seeds", ">= 1"),
        ("[study]\nseeds = [1, 1]\n", "study.seeds", "distinct"),
        ("[study]\nfigures = []\n", "study.figures", "non-empty list"),
        ("[settings]\ndelivery = 0.5\n[axes]\ndelivery = [0.5]\n", "axes.delivery", "one place"),
    ],
)
def test_a_bad_study_names_the_file_and_the_key(tmp_path, text, key, says):
    path = _write(tmp_path, text)
    with pytest.raises(StudyError) as err:
        load_study(path)
    assert err.value.key == key
    assert str(err.value).startswith(f"{path}: {key}: ") and says in str(err.value)


def test_a_file_that_is_not_toml_names_the_line(tmp_path):
    path = _write(tmp_path, "[study]\nname = 'x'\nseeds = \n")
    with pytest.raises(StudyError, match=r"study\.toml: not TOML: .*line 3"):
        load_study(path)


def test_a_changed_study_names_what_changed(tmp_path):
    stored = load_study(_write(tmp_path, GOOD)).identity()
    same = load_study(_write(tmp_path, GOOD.replace('["mean_error_m"]', '["nees_mean"]')))
    assert changed(stored, same) == []  # the figures do not change the rows
    other = load_study(_write(tmp_path, GOOD.replace("[0.5, 1.0]", "[0.5, 0.8]")))
    assert changed(stored, other) == ["axes.delivery: [0.5, 1.0] -> [0.5, 0.8]"]
    fewer = load_study(_write(tmp_path, GOOD.replace("seeds = 2", "seeds = 3")))
    assert changed(stored, fewer) == ["seeds: [0, 100] -> [0, 100, 200]"]


def test_rfloc_sweep_exits_2_on_a_bad_study_naming_the_key(tmp_path, capsys):
    from radio_emulator.sweep import cli

    path = _write(tmp_path, "[axes]\nmc_drawz = [5, 10]\n")
    assert cli.main([str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{path}: axes.mc_drawz: not an option of rfloc sim" in err
    assert not (tmp_path / "out").exists()  # nothing written for a study that cannot run


@pytest.mark.parametrize("runs, checked", [(None, 3), (9, 3), (2, 2), (0, 0)])
def test_a_setting_is_checked_on_one_run_per_arena_at_most(tmp_path, monkeypatch, runs, checked):
    """rfloc sim's plan checks each setting on at most 3 runs (one per arena of the paper
    scenario); a count its parser refuses never reaches the plan."""
    from radio_emulator.evaluation import sim_cli

    seen = []
    real = sim_cli.plan

    def plan(args, parser):
        seen.append(args.runs)
        return real(args, parser)

    monkeypatch.setattr(sim_cli, "plan", plan)
    text = "[study]\nname = 'n'\n[settings]\nduration = 2\n" + (
        "" if runs is None else f"runs = {runs}\n"
    )
    path = _write(tmp_path, text)
    if runs == 0:
        with pytest.raises(StudyError, match="--runs: must be >= 1"):
            load_study(path)
    else:
        assert len(load_study(path).cells) == 1
    assert seen == ([] if runs == 0 else [checked])
