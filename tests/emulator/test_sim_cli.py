"""rfloc-sim end to end: report JSON fields, plots, reproducibility and bad input."""

import json

import pytest

from radio_emulator.evaluation.sim_cli import main

REQUIRED = (
    "scenario",
    "profile",
    "runs",
    "robots",
    "simulated_s",
    "wall_s",
    "speed_x",
    "mean_error_m",
    "median_error_m",
    "p90_error_m",
    "max_error_m",
    "coverage",
    "nees_mean",
    "paper_frame",
)


def test_report_and_plots(tmp_path, capsys):
    report_path = tmp_path / "r.json"
    plots = tmp_path / "plots"
    code = main(
        [
            "--scenario",
            "paper",
            "--runs",
            "2",
            "--duration",
            "20",
            "--warmup",
            "5",
            "--report-json",
            str(report_path),
            "--plots",
            str(plots),
            "--no-progress",
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "coverage 3 sigma" in out and "mean error [m]" in out
    report = json.loads(report_path.read_text())
    for key in REQUIRED:
        assert key in report, key
    assert report["runs"] == 2 and report["robots"] == 5
    assert report["simulated_s"] == pytest.approx(40.0)
    assert sorted(report["coverage"], key=int) == [str(k) for k in range(1, 11)]
    assert all(0.0 <= v <= 1.0 for v in report["coverage"].values())
    for key in ("mean_error_m", "p90_error_m", "coverage", "nees_mean"):
        assert key in report["paper_frame"]
    assert report["samples"] == 2 * (20 - 5) * 20 * 5 * 4
    assert len(report["per_run"]) == 2
    assert 0.0 < report["mean_error_m"] < 5.0
    for name in ("fig3_error_histogram", "fig4_snapshot", "fig5_coverage", "error_over_time"):
        png = plots / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_seed_same_report(tmp_path):
    reports = []
    for k in range(2):
        p = tmp_path / f"{k}.json"
        assert (
            main(
                [
                    "--runs",
                    "1",
                    "--duration",
                    "15",
                    "--seed",
                    "3",
                    "--report-json",
                    str(p),
                    "--no-progress",
                ]
            )
            == 0
        )
        reports.append(json.loads(p.read_text()))
    for key in ("mean_error_m", "p90_error_m", "coverage", "nees_mean", "paper_frame"):
        assert reports[0][key] == reports[1][key]


def test_parallel_jobs_give_the_same_scores(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    args = ["--runs", "2", "--duration", "10", "--warmup", "2", "--no-progress"]
    assert main([*args, "--report-json", str(a)]) == 0
    assert main([*args, "--jobs", "2", "--report-json", str(b)]) == 0
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["mean_error_m"] == rb["mean_error_m"] and ra["coverage"] == rb["coverage"]


def test_trajectory_file(tmp_path):
    csv = tmp_path / "team.csv"
    lines = ["t,robot,x,y"]
    for k in range(201):
        t = k * 0.05
        for rid, (x, y) in enumerate([(0, 0), (4, 0), (0, 3), (5, 5)], start=1):
            lines.append(f"{t:.2f},{rid},{x + 0.05 * t},{y}")
    csv.write_text("\n".join(lines) + "\n")
    p = tmp_path / "r.json"
    assert (
        main(["--trajectory", str(csv), "--warmup", "2", "--report-json", str(p), "--no-progress"])
        == 0
    )
    report = json.loads(p.read_text())
    assert report["scenario"] == "trajectory" and report["robots"] == 4
    assert report["simulated_s"] == pytest.approx(10.0)


def test_bad_trajectory_is_a_clear_error(tmp_path, capsys):
    csv = tmp_path / "bad.csv"
    csv.write_text("t,robot,x,y\n0,1,0,0\n0,2,oops,0\n")
    assert main(["--trajectory", str(csv), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "bad.csv:3: field 'x': not a number: 'oops'" in err


def test_bad_arguments_exit_with_usage_error():
    with pytest.raises(SystemExit) as exc:
        main(["--delivery", "1.5"])
    assert exc.value.code == 2


def test_a_run_inside_the_warm_up_says_there_is_nothing_to_score(capsys):
    assert main(["--scenario", "paper", "--runs", "1", "--duration", "5", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "nothing to score: each run's 5 s lie within the 10-s warm-up" in out
    assert "coverage 1 sigma" not in out


# ---------------------------------------------------------------- measured ranges (issue 26)
def test_tiers4_runs_on_its_recorded_ranges_with_every_estimate_finite(tmp_path, capsys):
    """The real UWB session (15 s of it), each profile: the report says the radio measured
    ToF only, from the recording; no NaN anywhere; the default on measured ranges is uwb."""
    for profile in ("paper", "improved", None):
        path = tmp_path / f"{profile}.json"
        argv = ["--scenario", "tiers4", "--duration", "15", "--warmup", "5", "--no-progress"]
        assert (
            main([*argv, "--report-json", str(path)] + (["--profile", profile] * bool(profile)))
            == 0
        )
        report = json.loads(path.read_text())
        assert report["profile"] == (profile or "uwb")
        assert report["robots"] == 7 and report["samples"] > 0
        m = report["measurements"]
        assert (
            m["radio"].startswith("ToF (recorded: ") and "TIERS_case4_test3_ranges" in m["ranges"]
        )
        assert m["exchanges"] == 11068 and m["dropped"] == {"outside the truth's time span": 9}
        assert report["config"]["agent"]["ranging"]["tof_bias_m"] == 0.0  # not calibrated
        for key in ("mean_error_m", "p90_error_m", "nees_mean"):
            assert report[key] is not None and 0 < report[key] < 10
    assert "measurements: ToF (recorded:" in capsys.readouterr().out


def test_own_ranges_and_offsets_files_are_taken_and_bad_ones_named(tmp_path, capsys):
    from radio_emulator.world.scenarios import _shipped

    truth = _shipped("TIERS_case4_test3_groundtruth.csv")
    ranges = _shipped("TIERS_case4_test3_ranges.csv")
    offsets = tmp_path / "offsets.csv"
    offsets.write_text("robot,offset_m\n4,0.6\n")
    path = tmp_path / "r.json"
    argv = ["--trajectory", str(truth), "--ranges", str(ranges), "--duration", "12",
            "--warmup", "5", "--no-progress", "--profile", "improved"]  # fmt: skip
    assert main([*argv, "--range-offsets", str(offsets), "--report-json", str(path)]) == 0
    report = json.loads(path.read_text())
    assert report["config"]["agent"]["range_offsets_m"] == [[4, 0.6]]
    assert report["measurements"]["ranges"] == str(ranges)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,i,j,range_m\n0.5,1,2,-3\n")
    assert main([*argv[:2], "--ranges", str(bad), "--no-progress"]) == 2
    assert f"{bad}:2: field 'range_m'" in capsys.readouterr().err
    offsets.write_text("robot,offset_m\n4,far\n")
    assert main([*argv, "--range-offsets", str(offsets)]) == 2
    assert f"{offsets}:2: field 'offset_m'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as done:  # ranges need the truth of their session
        main(["--scenario", "paper", "--ranges", str(ranges)])
    assert done.value.code == 2


@pytest.mark.parametrize("rate_hz", [1.0, 25.0])
def test_ranges_at_1_and_25_hz_per_pair_give_estimates(tmp_path, rate_hz):
    """The TIERS truth with made-up ranges (the true distances plus 0.3 m) at the slowest
    and fastest supported rates per pair: the run estimates, and better than the offset."""
    import numpy as np

    from radio_emulator.world.scenarios import _shipped
    from radio_emulator.world.trajectory import load_csv

    truth_path = _shipped("TIERS_case4_test3_groundtruth.csv")
    truth = load_csv(truth_path)
    t = np.arange(truth.t_s[0], truth.t_s[0] + 30.0, 1.0 / rate_hz)
    p = truth.sampled(t - truth.t_s[0])
    lines = ["t,i,j,range_m"]
    n = len(truth.ids)
    for k, tk in enumerate(t):
        for a in range(n):
            for b in range(a + 1, n):
                d = float(np.hypot(*(p[k, a] - p[k, b]))) + 0.3
                lines.append(
                    f"{tk + 0.001 * (a * n + b):.4f},{truth.ids[a]},{truth.ids[b]},{d:.3f}"
                )
    ranges = tmp_path / "ranges.csv"
    ranges.write_text("\n".join(lines) + "\n")
    path = tmp_path / "r.json"
    argv = ["--trajectory", str(truth_path), "--ranges", str(ranges), "--duration", "30",
            "--no-progress", "--report-json", str(path)]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(path.read_text())
    assert report["samples"] > 0 and report["mean_error_m"] < 0.3
