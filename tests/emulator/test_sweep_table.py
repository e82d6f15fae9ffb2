"""A sweep's results table and summary (``radio_emulator/sweep/table.py``): rows read back
equal the rows written, a row cut short by a crash is dropped, and the summary's interval is
Student's t."""

from __future__ import annotations

import math
import textwrap

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from radio_emulator.sweep.study import load_study
from radio_emulator.sweep.table import (
    ResultsTable,
    engine_dependent,
    flatten,
    summarise,
    t_interval,
)

T_975_2 = 0.95 * math.sqrt(2.0 / (4 * 0.975 * 0.025))
"""Student's t 0.975 quantile for 2 degrees of freedom, in closed form: for 2 degrees,
``t_p = (2p - 1) sqrt(2 / (4 p (1 - p)))`` (4.3027, as the tables give)."""
SAME = 1e-12

values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**12), max_value=10**12),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(alphabet=st.characters(blacklist_categories=("Cs",)), min_size=1).filter(
        lambda s: s.strip() == s and not _looks_like_a_number(s) and s not in ("True", "False")
    ),
)


def _looks_like_a_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


@given(rows=st.lists(st.dictionaries(st.sampled_from("abcdef"), values, min_size=1), max_size=6))
@example(rows=[{"a": "0\r0", "b": "x,\ny"}])  # line ends and commas inside a field
def test_rows_read_back_equal_the_rows_written(tmp_path_factory, rows):
    path = tmp_path_factory.mktemp("table") / "results.csv"
    table = ResultsTable(path)
    for row in rows:
        table.append(row)
    again = ResultsTable(path)
    columns = again.columns
    assert again.rows == table.rows
    for row, got in zip(rows, again.rows, strict=True):
        assert got == {c: row.get(c) for c in columns}


def test_a_row_cut_short_is_dropped_and_the_rest_kept(tmp_path):
    path = tmp_path / "results.csv"
    table = ResultsTable(path)
    table.append({"cell": 0, "x": 1.5})
    table.append({"cell": 1, "x": 2.5})
    with path.open("a", encoding="utf-8") as f:
        f.write("2,3.")  # the sweep stopped while writing it
    again = ResultsTable(path)
    assert again.recovered_torn_row
    assert again.rows == [{"cell": 0, "x": 1.5}, {"cell": 1, "x": 2.5}]
    assert path.read_text().endswith("\n") and not ResultsTable(path).recovered_torn_row


def test_a_row_with_new_columns_widens_the_header(tmp_path):
    path = tmp_path / "results.csv"
    table = ResultsTable(path)
    table.append({"cell": 0, "a": 1})
    table.append({"cell": 1, "b": "x"})
    assert path.read_text().splitlines() == ["cell,a,b", "0,1,", "1,,x"]


def test_a_row_of_another_width_names_the_line(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text("cell,a\n0,1\n1,2,3\n")
    with pytest.raises(ValueError, match=r"results\.csv:3: a row of another width"):
        ResultsTable(path)


def test_a_report_flattens_to_dotted_fields_with_lists_as_json():
    report = {
        "mean_error_m": 0.5,
        "coverage": {"1": 0.4, "3": 0.99},
        "per_run": [{"a": 1, "wall_s": 2.0}, {"a": 2, "wall_s": 3.0}],
        "trajectories": ["x.csv"],
    }
    assert flatten(report) == {
        "mean_error_m": 0.5,
        "coverage.1": 0.4,
        "coverage.3": 0.99,
        "per_run.0.a": 1,
        "per_run.0.wall_s": 2.0,
        "per_run.1.a": 2,
        "per_run.1.wall_s": 3.0,
        "trajectories": '["x.csv"]',
    }
    assert engine_dependent("per_run.1.wall_s") and not engine_dependent("per_run.1.a")


def test_the_interval_is_students_t():
    mean, low, high = t_interval([1.0, 2.0, 3.0])  # s = 1, n = 3
    half = T_975_2 / math.sqrt(3)
    assert mean == 2.0
    assert low == pytest.approx(2.0 - half, abs=SAME) and high == pytest.approx(
        2.0 + half, abs=SAME
    )
    assert t_interval([4.0])[0] == 4.0 and math.isnan(t_interval([4.0])[1])


def test_the_summary_groups_the_seeds_of_each_setting(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        textwrap.dedent(
            """
            [study]
            seeds = 3
            figures = ["mean_error_m"]
            [settings]
            runs = 1
            duration = 2
            [axes]
            delivery = [0.5, 1.0]
            """
        )
    )
    study = load_study(path)
    rows = []
    for cell, error in zip(study.cells, [1.0, 2.0, 3.0, 10.0, 20.0, None], strict=True):
        ok = error is not None
        rows.append(
            {"cell_key": cell.key, "status": "ok" if ok else "failed", "mean_error_m": error}
        )
    first, second = summarise(study, rows)
    assert first["cell.delivery"] == 0.5 and first["seeds"] == 3 and first["failed"] == 0
    assert first["mean_error_m.mean"] == 2.0
    assert first["mean_error_m.ci95_high"] == pytest.approx(2.0 + T_975_2 / math.sqrt(3))
    assert second["seeds"] == 2 and second["failed"] == 1
    assert second["mean_error_m.mean"] == 15.0


TABLE_BYTES_PER_ROW = 2_000
"""What the table may hold in memory per row appended [bytes]: each cell's status line, not
its row (a report's row of 200 fields takes about 20 KB as a dict)."""


def test_the_table_keeps_each_cells_status_not_its_row(tmp_path):
    import tracemalloc

    rows = 300
    wide = {f"per_run.{k}.mean_error_m": 0.5 + k / 7 for k in range(200)}
    tracemalloc.start()
    try:
        table = ResultsTable(tmp_path / "results.csv")
        before = tracemalloc.get_traced_memory()[0]
        for cell in range(rows):
            table.append({"cell": cell, "cell_key": f"k{cell}", "status": "ok", **wide})
        held = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert held < TABLE_BYTES_PER_ROW * rows
    assert len(table.latest) == rows and table.latest["k7"]["status"] == "ok"
    assert len(table.rows) == rows  # read back from disk
    assert table.rows[7]["per_run.3.mean_error_m"] == wide["per_run.3.mean_error_m"]


def test_the_sweeps_text_columns_read_back_as_text(tmp_path):
    """A cell key of hex digits can look like a number (``12e4…`` like a float): read back as
    written, a re-run still knows the cell."""
    path = tmp_path / "results.csv"
    table = ResultsTable(path)
    keys = ["1234567890123456", "12e4567890123456"]
    for cell, key in enumerate(keys):
        table.append(
            {"cell": cell, "cell_key": key, "status": "ok", "version.numba": "0.68", "x": 1.5}
        )
    again = ResultsTable(path)
    assert list(again.latest) == keys
    assert [r["cell_key"] for r in again.rows] == keys
    assert again.rows[0]["version.numba"] == "0.68" and again.rows[0]["x"] == 1.5
