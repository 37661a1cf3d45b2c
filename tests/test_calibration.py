"""Calibration: target files, peak pairing, and recovering known parameters."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from solver_bridge.calibration import (
    FitParameter,
    Target,
    TargetError,
    Targets,
    calibrate,
    load_targets,
    match_peaks,
    model_peaks,
)
from solver_bridge.frf import Peak
from solver_bridge.track_parameters import TrackParameters


def _peak(f: float, mode: str, lam: float | None = None) -> Peak:
    return Peak(f, 1.0, mode, {}, lam)


def test_reference_peak_list_loads(reference, tmp_path):
    from conftest import REFERENCE

    t = load_targets(REFERENCE, "z")
    assert [p.name for p in t.peaks] == ["T1z", "T2z", "T3z", "T4z", "T5z", "T6z"]
    assert [p.f_hz for p in t.peaks] == [reference["hammer_vertical_measured_peaks"][k]["f"] for k in ("T1z", "T2z", "T3z", "T4z", "T5z", "T6z")]


def test_frf_csv_targets_are_its_peaks(tmp_path):
    f = np.geomspace(100, 8000, 800)
    mag = 1.0 / np.abs(1 - (f / 500.0) ** 2 + 0.05j * f / 500.0) + 0.5 / np.abs(1 - (f / 3000.0) ** 2 + 0.05j * f / 3000.0)
    p = tmp_path / "frf.csv"
    p.write_text("frequency_hz,magnitude\n" + "\n".join(f"{a},{b}" for a, b in zip(f, mag)))
    t = load_targets(p)
    assert len(t.peaks) == 2
    assert abs(t.peaks[0].f_hz / 500 - 1) < 0.01 and abs(t.peaks[1].f_hz / 3000 - 1) < 0.01


@pytest.mark.parametrize(
    "name, text",
    [("a.json", "{"), ("b.json", '{"peaks": [{"f": 1}]}'), ("c.csv", "1,2\n"), ("d.csv", "100,1\n200,nan\n300,1\n400,1\n500,1\n"),
     ("e.json", '{"peaks": [{"f_hz": -5}]}')],
)
def test_malformed_targets_name_the_file(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(TargetError, match=name):
        load_targets(p)


def test_pairing_prefers_the_right_kind_of_mode_over_the_nearest():
    targets = (Target(410, "T1", "full-track vertical resonance"), Target(1100, "T3", "sleeper first vertical bending"))
    peaks = [_peak(400, "full-track vertical resonance"), _peak(1090, "rail vertical bending"), _peak(1180, "sleeper vertical bending")]
    m = match_peaks(targets, peaks, 0.125)
    assert m[0][0].f_hz == 400 and m[1][0].f_hz == 1180 and all(ok for _, ok in m)


def test_pairing_keeps_frequency_order():
    targets = (Target(500), Target(600))
    m = match_peaks(targets, [_peak(590, ""), _peak(700, "")], 0.125)
    assert [pk.f_hz for pk, _ in m] == [590, 700]


@pytest.mark.slow
def test_calibration_recovers_a_known_pad_stiffness():
    """Synthetic measurement: the model with the pads 15% stiffer. Fitting the pad
    stiffness alone from the default must recover it (a local fit: the start lies within
    the basin of the right peak, as a calibration from published values does)."""
    truth = TrackParameters()
    truth = replace(truth, pad=replace(truth.pad, spring=replace(truth.pad.spring, k_z_n_per_m=17e6 * 1.15)))
    measured = [pk for pk in model_peaks(truth, "z", 250, 1500, 200) if pk.mode.startswith("full-track")][:1]
    targets = Targets("z", tuple(Target(pk.f_hz, "T1", "full-track vertical resonance") for pk in measured), "synthetic")
    fit = (FitParameter("pad.spring.k_z_n_per_m", 5e6, 6e7, "N/m", "T1"),)
    res = calibrate(TrackParameters(), targets, fit=fit, max_evaluations=25, n_freq=200)
    assert abs(res.fitted["pad.spring.k_z_n_per_m"] / (17e6 * 1.15) - 1) < 0.05
    assert abs(res.rows()[0]["error_pct"]) < 0.5


@pytest.mark.long
def test_calibration_from_published_parameters_reaches_targets():
    from conftest import REFERENCE

    res = calibrate(TrackParameters(), load_targets(REFERENCE, "z"), max_evaluations=70, global_samples=96, seed=1)
    d = res.as_dict()
    assert d["max_abs_error_pct"] < 5 and d["mean_abs_error_pct"] <= 3



def test_a_tube_sleeper_adds_its_wall_to_the_fit_and_refuses_a_wall_over_half_its_section():
    import dataclasses

    from solver_bridge.calibration import TUBE_WALL, fit_set
    from solver_bridge.joint_calibration import JOINT_FIT, joint_fit_for
    from solver_bridge.schema import ParameterError, validate
    from solver_bridge.track_parameters import TrackParameters

    solid = TrackParameters()
    tube = dataclasses.replace(solid, sleeper=dataclasses.replace(solid.sleeper, wall_thickness_m=0.003))
    assert TUBE_WALL not in fit_set(solid, "z") and TUBE_WALL in fit_set(tube, "z")
    assert TUBE_WALL not in fit_set(tube, "y")
    assert joint_fit_for(solid) == JOINT_FIT and len(joint_fit_for(tube)) == len(JOINT_FIT) + 1
    thick = dataclasses.replace(solid, sleeper=dataclasses.replace(solid.sleeper, wall_thickness_m=0.5 * solid.sleeper.height_m))
    with pytest.raises(ParameterError, match="sleeper.wall_thickness_m"):
        validate(thick)
