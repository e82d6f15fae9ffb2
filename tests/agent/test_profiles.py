"""Profiles as objects: chosen once by name, each supplying its own steps of the estimate."""

import numpy as np
import pytest

from radio_emulator.evaluation.simulation import Simulation
from radio_emulator.world.scenarios import build_runs
from rfloc_agent.estimator import profiles
from rfloc_agent.estimator.core import AgentCore
from rfloc_agent.estimator.profiles import (
    DEFAULT_PROFILE,
    PROFILES,
    AgentConfig,
    ImprovedProfile,
    PaperProfile,
    UwbProfile,
    profile_class,
    profile_ranging,
)
from rfloc_agent.estimator.ranging import RangingConfig


def test_the_profiles_are_registered_by_name():
    assert PROFILES == ("paper", "improved", "uwb")
    assert DEFAULT_PROFILE == "improved"
    assert profile_class("paper") is PaperProfile
    assert profile_class("improved") is ImprovedProfile
    assert profile_class("uwb") is UwbProfile
    with pytest.raises(ValueError, match=r"unknown profile 'magic'; expected one of"):
        profile_class("magic")


def test_the_core_runs_the_profile_its_config_names():
    for name, cls in (("paper", PaperProfile), ("improved", ImprovedProfile), ("uwb", UwbProfile)):
        core = AgentCore(1, (1, 2, 3), AgentConfig(profile=name))
        assert type(core.profile) is cls


def test_ranging_defaults_come_from_the_profile():
    assert profile_ranging("paper") == RangingConfig()
    assert profile_ranging("improved").rssi_censor_margin_db == 4.5
    assert AgentConfig(profile="improved").ranging.rssi_censor_margin_db == 4.5
    # the improved filters weigh RSSI as eight times noisier than the channel (paper: as is)
    assert profile_ranging("improved").rssi_var_dbm2 == 8 * RangingConfig().rssi_var_dbm2
    # and let the links' rates revert in 16 s; the paper's links keep constant velocity
    assert profile_ranging("improved").rate_time_constant_s == 16.0
    assert RangingConfig().rate_time_constant_s is None


def test_a_second_profile_of_one_name_is_refused():
    with pytest.raises(TypeError, match="exists already"):

        class Twin(PaperProfile):
            name = "paper"

    assert profile_class("paper") is PaperProfile


def test_a_new_profile_is_one_class():
    """A profile defined outside this package drives the core unchanged: here the paper's
    method under another name, which must then give the paper's estimates exactly."""

    class PaperAgain(PaperProfile):
        name = "paper-again"

    try:
        spec = build_runs("paper", 1, 6.0, seed=2)[0]
        runs = {}
        for name in ("paper", "paper-again"):
            sim = Simulation(spec, AgentConfig(profile=name))
            runs[name] = [e for k in range(120) for e in sim.step(k)]
        assert type(sim.agents[1].profile) is PaperAgain
        assert len(runs["paper"]) == len(runs["paper-again"]) > 0
        for a, b in zip(runs["paper"], runs["paper-again"], strict=True):
            assert (a.src, a.slot, a.ids) == (b.src, b.slot, b.ids)
            np.testing.assert_array_equal(a.pos_m, b.pos_m)
            np.testing.assert_array_equal(a.cov_m2, b.cov_m2)
        assert {e.profile for e in runs["paper-again"]} == {"paper-again"}
    finally:
        profiles._REGISTRY.pop("paper-again", None)


def test_profile_defaults_and_overrides():
    assert AgentConfig(profile="improved").ranging.rssi_censor_margin_db == 4.5
    assert AgentConfig(profile="paper").ranging.rssi_censor_margin_db is None
    custom = profile_ranging("improved", accel_noise_m2_s3=1.0)
    assert custom.rssi_censor_margin_db == 4.5 and custom.accel_noise_m2_s3 == 1.0
    with pytest.raises(ValueError, match="unknown profile"):
        profile_ranging("best")
    with pytest.raises(ValueError, match="prior_sd_fraction"):
        AgentConfig(profile="improved", prior_sd_fraction=0.0)


def test_an_agent_config_file_names_the_schedule_and_the_command_line_overrides_it(tmp_path):
    from rfloc_agent.cli import build_parser
    from rfloc_agent.options import estimator_config

    def config(*argv: str):
        args = build_parser().parse_args(["--robot-id", "1", *argv])
        return estimator_config(args, config_file=args.config)

    path = tmp_path / "agent.toml"
    path.write_text('[agent]\nprofile = "paper"\nranging_schedule = "neediest"\n')
    chosen = config("--config", str(path))
    assert (chosen.profile, chosen.ranging_schedule) == ("paper", "neediest")
    overridden = config("--config", str(path), "--ranging-schedule", "round-robin")
    assert overridden.ranging_schedule == "round-robin"
    assert config("--config", str(path), "--profile", "improved").profile == "improved"
    assert config("--profile", "improved").ranging_schedule == "auto"
    assert config("--profile", "paper").ranging_schedule == "round-robin"
    path.write_text('[agent]\nranging_schedule = "random"\n')
    with pytest.raises(ValueError, match=f"{path}: ranging_schedule must be one of"):
        config("--config", str(path))
    path.write_text("[ranging]\nrssi_sd = 1.0\n")
    with pytest.raises(ValueError, match=r"\[ranging\] unknown field 'rssi_sd'"):
        config("--config", str(path))


def test_old_rows_age_at_the_links_rms_rate_with_their_uncertainty_counted_up_to_a_cap():
    core = AgentCore(1, (1, 2, 3, 4), AgentConfig(profile="improved"))
    cap = core.config.stale_rate_var_cap_m2_s2
    assert cap == 1.0
    links = core.links
    links.initialised[:] = [True, True, False]
    links.x[:, 1] = [0.3, -0.4, 9.0]  # m/s; the third link has never been measured
    links.P[:, 1, 1] = [0.2, 4.0, 9.0]  # (m/s)^2; 4: the link model's stationary bound
    expected = np.sqrt((0.3**2 + 0.2 + 0.4**2 + cap) / 2)
    assert core.profile._stale_speed(links) == pytest.approx(expected, rel=1e-12)
    links.x[:, 1] = 0.0  # at rest and certain of it: the floor
    links.P[:, 1, 1] = 0.0
    floor = core.config.stale_speed_floor_m_s
    assert core.profile._stale_speed(links) == floor
    links.initialised[:] = False
    assert core.profile._stale_speed(links) == floor
    fixed = AgentCore(1, (1, 2, 3, 4), AgentConfig(profile="improved", stale_speed_m_s=0.7))
    assert fixed.profile._stale_speed(links) == 0.7
    with pytest.raises(ValueError, match="stale_rate_var_cap_m2_s2 must be >= 0"):
        AgentConfig(stale_rate_var_cap_m2_s2=-1.0)


def test_an_agent_config_file_tunes_the_window_and_names_a_bad_field(tmp_path):
    from rfloc_agent.cli import build_parser
    from rfloc_agent.options import estimator_config

    path = tmp_path / "agent.toml"
    path.write_text('[agent]\nprofile = "uwb"\n[agent.window]\nwindow_s = 6.0\n')
    args = build_parser().parse_args(["--robot-id", "1", "--config", str(path)])
    chosen = estimator_config(args, config_file=args.config)
    assert chosen.positions_window and chosen.window.window_s == 6.0
    assert chosen.window.exchange_sd_m == 0.25  # the profile's default kept
    path.write_text('[agent]\nprofile = "uwb"\n[agent.window]\nlag_s = 6.0\n')
    with pytest.raises(ValueError, match=r"agent.toml: \[agent.window\] unknown field 'lag_s'"):
        estimator_config(args, config_file=args.config)
