"""Rig configuration: the default is the calibrated rig (the joint fit), ``published`` the
study's, bad fields are named."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver_bridge.track_parameters import default_clipped_sleepers
from twin.config import ConfigError, dump_config, load_config


def test_presets_and_config_bases():
    """No --config: the calibrated rig; ``published`` the study's. A file lists what
    differs from the calibrated rig, or from the published one with
    ``base = "published"``; an unknown base is named."""
    cfg, pub = load_config(), load_config("published")
    assert cfg == load_config("calibrated")
    assert pub.track.pad.spring.k_z_n_per_m != cfg.track.pad.spring.k_z_n_per_m  # fitted
    assert cfg.wheel.guiding_block_mass_kg > pub.wheel.guiding_block_mass_kg  # fitted to P2
    from solver_bridge.rolling_parameters import WheelAssembly
    from solver_bridge.track_parameters import TrackParameters

    assert pub.track == TrackParameters() and pub.wheel == WheelAssembly()  # the study's = the code's defaults
    from twin.config import config_from_toml

    over = config_from_toml("[condition]\npreload_n = 3000.0\n")
    assert over.condition.preload_n == 3000.0 and over.track == cfg.track and over.wheel == cfg.wheel
    base_pub = config_from_toml('base = "published"\n[condition]\npreload_n = 3000.0\n')
    assert base_pub.track == pub.track and base_pub.wheel == pub.wheel and base_pub.condition.preload_n == 3000.0
    with pytest.raises(ConfigError, match="base"):
        config_from_toml('base = "measured"\n')
    # the flexible-web candidate: the calibrated rig's layout and wheel modes, the rail on its web
    fw = load_config("flexible-web")
    assert fw.track.rail.flexible_web and not cfg.track.rail.flexible_web
    assert fw.track.layout == cfg.track.layout and fw.wheel.flexible_modes == cfg.wheel.flexible_modes
    assert config_from_toml('base = "flexible-web"\n').track == fw.track


def test_published_preset_equals_the_study(reference):
    cfg = load_config("published")
    t = cfg.track
    for axis, key in (("x", "longitudinal"), ("y", "lateral"), ("z", "vertical")):
        ref_f = reference["fastening_per_rail_seat"][key]
        ref_p = reference["rubber_pad_ballast"][key]
        assert getattr(t.fastening.clipped, f"k_{axis}_n_per_m") == ref_f["k"]
        assert getattr(t.fastening.clipped, f"c_{axis}_ns_per_m") == ref_f["c"]
        assert getattr(t.pad.spring, f"k_{axis}_n_per_m") == ref_p["k"]
        assert getattr(t.pad.spring, f"c_{axis}_ns_per_m") == ref_p["c"]
    rig = reference["rig"]
    assert t.layout.n_sleepers == rig["sleepers"]
    assert t.layout.ring_diameter_m == rig["ring_diameter"]
    assert t.layout.sensor_sleeper == rig["sensor_sleeper"]
    assert math.isclose(np.mean(t.layout.spans_m()), rig["sleeper_span_mean"], rel_tol=0.01)
    assert len(t.joints.arc_positions_from_sensor_m) == rig["rail_joints"]
    assert t.material.youngs_modulus_pa == reference["materials"]["E"]
    assert cfg.wheel.suspension_stiffness_n_per_m == rig["suspension_stiffness"]
    assert cfg.condition.preload_n == reference["nominal_condition"]["preload"]
    assert math.isclose(cfg.condition.speed_m_per_s, reference["nominal_condition"]["speed"], rel_tol=0.01)


def test_clip_pattern_follows_rig_rule():
    clips = default_clipped_sleepers(100, 75)
    gaps = np.diff(list(clips) + [clips[0] + 100])
    assert set(gaps.tolist()) <= {3, 4}, "clips every three or four sleepers, including across sleeper 100 -> 1"
    assert 75 in clips
    assert len(clips) == 29


def test_toml_round_trip(tmp_path):
    cfg = load_config()
    p = tmp_path / "rig.toml"
    p.write_text(dump_config(cfg))
    assert load_config(p) == cfg


@pytest.mark.parametrize(
    "text, field",
    [
        ("[track.fastening.clipped]\nk_z_n_per_m = -2.9e8\n", "track.fastening.clipped.k_z_n_per_m"),
        ("[track.pad.spring]\nk_zz = 1.0\n", "track.pad.spring.k_zz"),
        ("[condition]\npreload_n = 9000.0\n", "condition.preload_n"),
        ("[condition]\nangle_of_attack_rad = 0.05\n", "condition.angle_of_attack_rad"),
        ("[track.layout]\nclipped_sleepers = [1, 101]\n", "track.layout.clipped_sleepers"),
        ("[track.layout]\nsensor_sleeper = 0\n", "track.layout.sensor_sleeper"),
        ("[track.mesh]\nsleeper_elements = 7\n", "track.mesh.sleeper_elements"),
        ('[track.rail]\narea_m2 = "big"\n', "track.rail.area_m2"),
        ("[track.sleeper]\nheight_m = nan\n", "track.sleeper.height_m"),
        ("[simulation]\ncoupled_damping = true\nlump_above_hz = 2000.0\n", "simulation.coupled_damping"),
        ("[simulation]\ncoupled_damping = 1\n", "simulation.coupled_damping"),
    ],
)
def test_bad_field_is_named(tmp_path, text, field):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    msg = str(exc.value)
    assert field in msg and str(p) in msg and "\n" not in msg


def test_unreadable_config(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    p = tmp_path / "broken.toml"
    p.write_text("[track\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_config(p)


def test_a_partial_table_keeps_the_parents_defaults(tmp_path):
    # only the vertical stiffness is given: lateral/longitudinal stay the published ones
    p = tmp_path / "rig.toml"
    p.write_text("[track.fastening.clipped]\nk_z_n_per_m = 3.2e8\n")
    cfg = load_config(p)
    ref = load_config(None).track.fastening.clipped
    got = cfg.track.fastening.clipped
    assert got.k_z_n_per_m == 3.2e8
    assert (got.k_x_n_per_m, got.k_y_n_per_m, got.c_z_ns_per_m) == (ref.k_x_n_per_m, ref.k_y_n_per_m, ref.c_z_ns_per_m)


def test_a_missing_clip_on_a_sleeper_without_one_is_a_one_line_error(tmp_path):
    # [effects.missing_clip] on an unclipped sleeper: named at load, exit 2 from the CLI
    # (it was a traceback and exit 1 when the effect was applied)
    import subprocess
    import sys

    from twin.config import config_from_toml

    clipped = load_config(None).track.layout.clipped_sleepers
    bare = next(s for s in range(1, 101) if s not in clipped)
    with pytest.raises(ConfigError, match=f"effects.missing_clip.sleeper: sleeper {bare} has no clip"):
        config_from_toml(f"[effects.missing_clip]\nsleeper = {bare}\n")
    assert config_from_toml(f"[effects.missing_clip]\nsleeper = {clipped[0]}\n").effects == {
        "missing_clip": {"sleeper": float(clipped[0])}}
    f = tmp_path / "clip.toml"
    f.write_text(f"[effects.missing_clip]\nsleeper = {bare}\n")
    r = subprocess.run([sys.executable, "-m", "twin.cli", "simulate", "--config", str(f), "--duration", "0.1",
                        "--out", str(tmp_path / "o.npz")], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "effects.missing_clip.sleeper" in r.stderr and not (tmp_path / "o.npz").exists()
