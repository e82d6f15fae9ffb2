import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from radio_emulator.world.arena import (
    ARENA_NAMES,
    MotionConfig,
    cyberrescue_arena,
    generate_trajectory,
)
from radio_emulator.world.scenarios import mrclam6
from radio_emulator.world.trajectory import Trajectory, TrajectoryError, load_csv, write_csv


def write(tmp_path, text, name="t.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_load_and_interpolate(tmp_path):
    p = write(tmp_path, "t,robot,x,y\n0,1,0,0\n0,2,5,5\n1,1,2,0\n1,2,5,7\n")
    tr = load_csv(p)
    assert tr.ids == (1, 2)
    np.testing.assert_allclose(tr.positions_at(0.25), [[0.5, 0.0], [5.0, 5.5]])
    np.testing.assert_allclose(tr.positions_at(5.0), [[2.0, 0.0], [5.0, 7.0]])  # held at the end


def test_robots_sampled_at_different_times_are_resampled(tmp_path):
    p = write(tmp_path, "t,robot,x,y\n0,1,0,0\n2,1,2,0\n0.5,2,0,0\n1.5,2,0,1\n")
    tr = load_csv(p)
    np.testing.assert_allclose(tr.t_s, [0.5, 1.5])
    np.testing.assert_allclose(tr.xy_m[:, 0, 0], [0.5, 1.5])


@pytest.mark.parametrize(
    "text, message",
    [
        ("", r"t\.csv:1: empty file"),
        ("time,robot,x,y\n", r"t\.csv:1: header must be"),
        ("t,robot,x,y\n0,1,0,0\n0,2,abc,0\n", r"t\.csv:3: field 'x': not a number: 'abc'"),
        ("t,robot,x,y\n0,1,0,0\n1,x,0,0\n", r"t\.csv:3: field 'robot': not an integer"),
        ("t,robot,x,y\n0,1,0,0\n1,1,0\n", r"t\.csv:3: expected 4 fields, got 3"),
        ("t,robot,x,y\n0,1,0,nan\n", r"t\.csv:2: field 'y': not finite"),
        ("t,robot,x,y\n1,1,0,0\n1,1,1,1\n", r"t\.csv:3: field 't': time 1.0 of robot 1 does not"),
        ("t,robot,x,y\n0,1,0,0\n1,1,0,0\n", r"need at least 2 robots"),
        ("t,robot,x,y\n0,1,0,0\n1,1,0,0\n0,2,0,0\n", r"robot 2 has fewer than 2 samples"),
    ],
)
def test_bad_csv_names_file_line_and_field(tmp_path, text, message):
    with pytest.raises(TrajectoryError, match=message):
        load_csv(write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(TrajectoryError, match="cannot open"):
        load_csv(tmp_path / "nope.csv")


@given(st.integers(2, 6), st.integers(2, 20), st.integers(0, 1000))
def test_write_then_load_round_trip(n, samples, seed):
    import tempfile
    from pathlib import Path

    rng = np.random.default_rng(seed)
    xy = np.round(rng.uniform(-50, 50, size=(samples, n, 2)), 3)
    tr = Trajectory(tuple(range(1, n + 1)), np.arange(samples) * 0.05, xy)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "rt.csv"
        write_csv(tr, path)
        back = load_csv(path)
    np.testing.assert_allclose(back.t_s, tr.t_s, atol=1e-9)
    np.testing.assert_allclose(back.xy_m, tr.xy_m, atol=1e-9)


def test_shipped_mrclam6():
    tr = mrclam6()
    assert tr.ids == (1, 2, 3, 4, 5)
    assert tr.duration_s == pytest.approx(771.85)
    np.testing.assert_allclose(np.diff(tr.t_s), 0.05, atol=1e-9)


# --- arenas and generated paths -----------------------------------------------------------
@pytest.mark.parametrize("name", ARENA_NAMES)
def test_arenas_load(name):
    a = cyberrescue_arena(name)
    assert (a.width_m, a.height_m) == (28.0, 14.0)
    assert a.starts_m.shape == (5, 2)
    assert len(a.walls) > 0


@pytest.mark.parametrize("name", ARENA_NAMES)
def test_generated_paths_stay_in_free_space_and_respect_speed(name):
    arena = cyberrescue_arena(name)
    motion = MotionConfig()
    tr = generate_trajectory(arena, 5, 120.0, seed=3, motion=motion)
    np.testing.assert_allclose(tr.xy_m[0], arena.starts_m)
    step = np.hypot(*np.diff(tr.xy_m, axis=0).transpose(2, 0, 1))
    assert step.max() / 0.05 <= motion.speed_range_m_s[1] + 1e-9
    # every 50 ms step is a segment that keeps clear of the walls (small slack for the grid)
    for k in range(0, tr.t_s.size - 1, 7):
        for j in range(5):
            a, b = tr.xy_m[k, j], tr.xy_m[k + 1, j]
            assert arena.clearance(a, b) >= motion.clearance_m - 1e-6
            assert not arena.inside_wall(a)


def test_generation_is_seeded_and_per_robot():
    arena = cyberrescue_arena("1")
    a = generate_trajectory(arena, 5, 30.0, seed=1)
    b = generate_trajectory(arena, 5, 30.0, seed=1)
    c = generate_trajectory(arena, 7, 30.0, seed=1)
    np.testing.assert_array_equal(a.xy_m, b.xy_m)
    np.testing.assert_array_equal(a.xy_m, c.xy_m[:, :5])
    assert not np.array_equal(a.xy_m, generate_trajectory(arena, 5, 30.0, seed=2).xy_m)


def test_arena_errors(tmp_path):
    from radio_emulator.world.arena import ArenaError, load_arena

    lab = write(tmp_path, '<Lab Width="28" Height="x"></Lab>', "lab.xml")
    grid = write(tmp_path, '<Grid><Position X="1" Y="1"/></Grid>', "grid.xml")
    with pytest.raises(ArenaError, match=r"lab\.xml: <Lab> attribute 'Height' is not a number"):
        load_arena(lab, grid)
    with pytest.raises(ValueError, match="unknown arena"):
        cyberrescue_arena("9")
