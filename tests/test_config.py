"""Configuration files: every shipped one loads; each kind of mistake stops with file, key and reason."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from kpid.config import Config, load_config
from kpid.errors import (
    ConfigError,
    InvertedBoundsError,
    KpidError,
    MissingFileError,
    OutOfRangeError,
    UnknownKeyError,
    UnknownSolverError,
    WrongTypeError,
)
from kpid.resources import configs_dir, default_config_path

SHIPPED = sorted(configs_dir().glob("*.toml"))


def test_shipped_configs_exist():
    """kpid ships at least sim.toml (the default) and g1.toml."""
    names = {p.name for p in SHIPPED}
    assert {"sim.toml", "g1.toml"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_config_loads(path: Path):
    cfg = load_config(path)
    assert isinstance(cfg, Config)
    assert cfg.model_path().is_file()
    assert cfg.zenoh_config_path().is_file()


def test_default_is_the_embedded_mujoco_g1_with_the_papers_numbers():
    cfg = load_config()
    assert Path(cfg.source) == default_config_path().resolve()
    assert cfg.backend == "mujoco" and cfg.robot == "g1"
    assert cfg.model_path().name == "g1.xml"
    assert (cfg.rates.impedance_hz, cfg.rates.estimator_hz, cfg.rates.adaptation_hz) == (500, 200, 100)
    imp = cfg.impedance
    assert imp.kp_trans_n_m == 300 and tuple(imp.kp_trans_bounds_n_m) == (30, 1000)
    assert imp.kp_soft_trans_n_m == 100 and imp.damping_ratio == 1.0
    assert cfg.adaptation.solver == "daqp"


def test_default_zenoh_config_is_loopback_only_without_multicast():
    import zenoh

    cfg = load_config()
    zc = zenoh.Config.from_file(str(cfg.zenoh_config_path()))
    assert zc.get_json("listen/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert zc.get_json("scouting/multicast/enabled") == "false"


def _write(tmp_path: Path, text: str) -> Path:
    shutil.copy(configs_dir() / "zenoh.json5", tmp_path / "zenoh.json5")
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, error, key",
    [
        ("robot = 'g1'\ncolour = 'red'\n", UnknownKeyError, "colour"),
        ("[impedance]\nkp_trans_nm = 300.0\n", UnknownKeyError, "impedance.kp_trans_nm"),
        ("[rates]\nimpedance_hz = 'fast'\n", WrongTypeError, "rates.impedance_hz"),
        ("backend = 'ros'\n", WrongTypeError, "backend"),
        ("[rates]\nimpedance_hz = 5.0\n", OutOfRangeError, "rates.impedance_hz"),
        ("[rates]\nadaptation_hz = 400.0\n", OutOfRangeError, "rates.adaptation_hz"),
        ("[rates]\nadaptation_hz = 30.0\n", OutOfRangeError, "rates.adaptation_hz"),  # 500 / 30 is not whole
        ("[safety]\nstale_state_s = -1.0\n", OutOfRangeError, "safety.stale_state_s"),
        ("robot = 'G1 Robot!'\n", OutOfRangeError, "robot"),
        ("[impedance]\nkp_trans_bounds_n_m = [1000.0, 30.0]\n", InvertedBoundsError, "impedance.kp_trans_bounds_n_m"),
        ("[adaptation]\nsolver = 'nosuchsolver'\n", UnknownSolverError, "adaptation.solver"),
        ("[model]\npath = 'does_not_exist.xml'\n", MissingFileError, "model.path"),
        ("[zenoh]\nconfig_file = 'nope.json5'\n", MissingFileError, "zenoh.config_file"),
        # a stream may not drive the palm at the safety speed limit (1.5 m/s by default)
        ("[motion]\nstream_max_speed_m_s = 2.0\n", ConfigError, "motion.stream_max_speed_m_s"),
    ],
)
def test_each_kind_of_mistake_names_file_key_and_reason(tmp_path, text, error, key):
    p = _write(tmp_path, text)
    with pytest.raises(error) as info:
        load_config(p)
    err = info.value
    assert isinstance(err, ConfigError) and isinstance(err, KpidError)
    assert err.file == str(p.resolve())
    assert err.key == key, str(err)
    assert err.reason
    assert str(p.resolve()) in str(err) and key in str(err)


@pytest.mark.parametrize(
    "text, error, key, value",
    [
        ("[estimator]\ncutoff_hz = -1.0\n", OutOfRangeError, "estimator.cutoff_hz", -1.0),
        ("[motion]\nlead_max_m = inf\n", OutOfRangeError, "motion.lead_max_m", float("inf")),
        ("[adaptation]\nnorm_facets = 8.5\n", WrongTypeError, "adaptation.norm_facets", 8.5),
        ("[sim]\nphysics_hz = 3000.0\n", OutOfRangeError, "sim.physics_hz", 3000.0),
        ("[impedance]\nkp_trans_bounds_n_m = [1000.0, 30.0]\n", InvertedBoundsError, "impedance.kp_trans_bounds_n_m", [1000.0, 30.0]),
    ],
)
def test_a_bad_value_is_carried_and_shown(tmp_path, text, error, key, value):
    """The error carries the offending value from the file and its message ends with it."""
    with pytest.raises(error) as info:
        load_config(_write(tmp_path, text))
    assert info.value.key == key and info.value.value == value
    assert str(info.value).endswith(f", got {value!r}"), str(info.value)


def test_not_toml_is_a_config_error(tmp_path):
    p = _write(tmp_path, "robot = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(p)


def test_missing_config_file_is_named(tmp_path):
    with pytest.raises(MissingFileError) as info:
        load_config(tmp_path / "absent.toml")
    assert "absent.toml" in str(info.value)


def test_overrides_are_checked_like_the_file():
    assert load_config(overrides={"robot": "g1b"}).robot == "g1b"
    with pytest.raises(OutOfRangeError):
        load_config(overrides={"robot": "not valid"})


def test_relative_paths_resolve_against_the_file(tmp_path):
    p = _write(tmp_path, "[logging]\ndir = 'logs'\n")
    assert load_config(p).log_dir() == (tmp_path / "logs").resolve()


def test_g1_section_defaults_are_dry_run_arm_sdk_and_it_can_be_set(tmp_path):
    """[g1] defaults: domain 0, DDS default interface, arm_sdk, dry run, state CRC checked, 2 s ramps,
    legs not commanded; a file can set them."""
    g1 = load_config().g1
    assert (g1.domain_id, g1.interface, g1.topic, g1.dry_run, g1.check_state_crc, g1.ramp_s, g1.legs) == (0, "", "arm_sdk", True, True, 2.0, "none")
    p = _write(tmp_path, "[g1]\ndomain_id = 1\ninterface = 'lo'\ndry_run = false\ntopic = 'lowcmd'\nlegs = 'hold_measured'\n")
    g1 = load_config(p).g1
    assert (g1.domain_id, g1.interface, g1.dry_run, g1.topic, g1.legs) == (1, "lo", False, "lowcmd", "hold_measured")


@pytest.mark.parametrize(
    "text, error, key",
    [
        ("[g1]\ndryrun = false\n", UnknownKeyError, "g1.dryrun"),
        ("[g1]\ntopic = 'lowstate'\n", WrongTypeError, "g1.topic"),
        ("[g1]\nlegs = 'stand'\n", WrongTypeError, "g1.legs"),
        ("[g1]\ndomain_id = 300\n", OutOfRangeError, "g1.domain_id"),
        ("[g1]\nramp_s = 0.0\n", OutOfRangeError, "g1.ramp_s"),
    ],
)
def test_g1_section_mistakes_name_the_key(tmp_path, text, error, key):
    with pytest.raises(error) as info:
        load_config(_write(tmp_path, text))
    assert info.value.key == key, str(info.value)


def test_the_control_side_publishes_every_nth_tick_of_the_rates(tmp_path):
    """impedance_hz / adaptation_hz gives the ticks between the control side's publications."""
    assert load_config().rates.ticks_per_adaptation == 5
    cfg = load_config(_write(tmp_path, "[rates]\nimpedance_hz = 250.0\nestimator_hz = 125.0\nadaptation_hz = 50.0\n"))
    assert cfg.rates.ticks_per_adaptation == 5 and cfg.rates.impedance_hz == 250.0
