"""The ``vtrack`` command line as a user runs it: real processes, JSON, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def vtrack(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "twin.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def test_hammer_json_contract(tmp_path):
    png = tmp_path / "frf.png"
    r = vtrack("hammer", "--direction", "z", "--points", "120", "--fmin", "200", "--fmax", "8000", "--json", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)  # stdout is exactly one JSON document
    assert set(doc) >= {"direction", "sleeper", "frequencies_hz", "accelerance_mag", "accelerance_phase_rad", "peaks"}
    assert doc["direction"] == "z" and doc["sleeper"] == 75
    assert len(doc["frequencies_hz"]) == len(doc["accelerance_mag"]) == len(doc["accelerance_phase_rad"]) == 120
    assert doc["peaks"] and all({"f_hz", "mag", "mode"} <= set(p) for p in doc["peaks"])
    assert any(p["mode"].startswith("full-track") for p in doc["peaks"])
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, needle",
    [
        (("hammer", "--direction", "z", "--sleeper", "0"), "--sleeper"),
        (("hammer", "--direction", "z", "--sleeper", "101"), "--sleeper"),
        (("hammer", "--direction", "z", "--fmax", "25000"), "validity"),
        (("hammer", "--direction", "w"), "--direction"),
        (("modes", "--fmax", "30000"), "validity"),
        (("calibrate", "--target", "/nonexistent/peaks.csv", "--out", "x.toml"), "/nonexistent/peaks.csv"),
    ],
)
def test_bad_input_one_line_exit_2(args, needle, tmp_path):
    r = vtrack(*args, cwd=tmp_path)
    assert r.returncode == 2
    assert needle in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert r.stdout == ""


def test_negative_stiffness_config_exit_2(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[track.fastening.clipped]\nk_z_n_per_m = -1.0\n")
    r = vtrack("hammer", "--direction", "z", "--config", str(cfg))
    assert r.returncode == 2
    assert "track.fastening.clipped.k_z_n_per_m" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_unreadable_target_file_exit_2(tmp_path):
    bad = tmp_path / "frf.csv"
    bad.write_text("frequency,magnitude\n100,1\n90,2\n")
    r = vtrack("calibrate", "--target", str(bad), "--out", str(tmp_path / "o.toml"))
    assert r.returncode == 2 and str(bad) in r.stderr
    binary = tmp_path / "peaks.json"
    binary.write_bytes(b"\x00\xff{not json")
    r = vtrack("calibrate", "--target", str(binary), "--out", str(tmp_path / "o.toml"))
    assert r.returncode == 2 and str(binary) in r.stderr
    assert not (tmp_path / "o.toml").exists()
