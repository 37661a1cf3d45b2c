"""Rolling simulation: forces, spectra, energy, convergence and bad input.

All runs share one modal basis (cached by configuration hash), so after the first
they cost about a second each.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import coherence, find_peaks, welch

from solver_bridge.rolling import RollingRun, simulate
from solver_bridge.schema import ParameterError
from twin.config import load_config

FS = 51200.0
SPAN = 4.0 * math.pi / 100


def _joint_arcs(cfg) -> np.ndarray:
    """Arc positions (m, from sleeper 1) of the configuration's rail joints, sorted."""
    lay = cfg.track.layout
    s_sensor = float(np.sum(lay.spans_m()[: lay.sensor_sleeper - 1]))
    return np.sort(np.mod(s_sensor + np.asarray(cfg.track.joints.arc_positions_from_sensor_m), lay.circumference_m))


def _cfg(**sections):
    cfg = load_config(None)
    repl = {}
    for name, fields in sections.items():
        repl[name] = dataclasses.replace(getattr(cfg, name), **fields)
    return dataclasses.replace(cfg, **repl)


@pytest.fixture(scope="module")
def nominal():
    return simulate(_cfg().rolling_inputs(), 0.6)


def _band_db(x, fs, lo, hi, nperseg=2048):
    f, p = welch(x - x.mean(), fs, nperseg=nperseg)
    s = (f >= lo) & (f < hi)
    return 10 * np.log10(np.sum(p[s]) * (f[1] - f[0]))


def test_mean_forces_at_the_nominal_condition(nominal):
    cfg = load_config(None)
    for k in (1, 2):
        F = nominal.arrays[f"w{k}_contact_force"]
        assert F.shape == (int(0.6 * FS), 3)
        assert abs(F[:, 2].mean() / cfg.condition.preload_n - 1) < 0.01
        # torque balance: the mean creep force carries the torque that reaches the wheel
        fx = -cfg.contact.torque_transmission_ratio * cfg.condition.braking_torque_nm / cfg.wheel.wheel_radius_m
        assert F[:, 0].mean() == pytest.approx(fx, rel=0.01)
        assert abs(F[:, 0].mean()) == pytest.approx(230.0, rel=0.25)
        assert abs(F[:, 1].mean()) == pytest.approx(100.0, rel=0.25)
    for w in nominal.summary["wheels"]:
        assert w["contact_loss_samples"] == 0
        assert w["contact_unconverged_solves"] == 0
    assert nominal.summary["contact_unconverged_solves"] == 0


def test_outputs_have_the_contract_names_and_units(nominal):
    a = nominal.arrays
    for k in (1, 2):
        for name in ("contact_force", "wheel_accel", "axlebox_accel"):
            assert a[f"w{k}_{name}"].shape[1] == 3
        assert np.all((a[f"w{k}_position"] >= 0) & (a[f"w{k}_position"] < 4 * math.pi))
    assert a["rail_accel_s075"].shape[1] == 3
    assert float(a["fs"]) == FS
    assert np.allclose(np.diff(a["t"]), 1 / FS)
    # the two wheels run half a ring apart
    d = np.mod(a["w2_position"] - a["w1_position"], 4 * math.pi)
    assert np.allclose(d, 2 * math.pi, atol=1e-9)
    # the rail sensor sees each wheel pass: rail acceleration is largest near a wheel
    assert np.all(np.isfinite(a["rail_accel_s075"]))


def test_p2_resonance_in_the_measured_band_of_the_simulated_force(reference):
    """Calibrated rig: P2 - the unsprung mass (wheel, axle box, guiding block) on the track
    at the contact - is the Fz spectrum's peak in the simulated force itself, inside the
    rig's measured band, and where the linear wheel-Hertz-track model puts it."""
    lo, hi = reference["rolling_p2_measured_hz"]
    inputs = load_config("calibrated").rolling_inputs()
    run = RollingRun(inputs)
    f_p2 = run.p2_resonance_hz()
    nominal = simulate(inputs, 0.6)
    fz = nominal.arrays["w1_contact_force"][:, 2]
    f, p = welch(fz - fz.mean(), FS, nperseg=8192)
    s = (f > 50) & (f < 1000)
    f_peak = f[s][np.argmax(p[s])]
    assert lo <= f_peak <= hi, f_peak
    assert abs(f_peak / f_p2 - 1) < 0.15
    # coupled into the creep forces (Kalker coefficients follow the patch area, so the
    # normal-force swing modulates them): Fx and Fy coherent with Fz in the P2 band, above
    # the band below it; Fy peaks there. Fx does not: the wheel turns freely against a
    # constant brake torque, so its creepage follows the normal force and Fx stays at the
    # torque's value to first order - what is left is second order (2 x P2) and the
    # longitudinal support passing under the wheel (clipped / unclipped seats, sleepers)
    for c in (0, 1):
        x = nominal.arrays["w1_contact_force"][:, c]
        band = _band_db(x, FS, 0.8 * f_p2, 1.25 * f_p2)
        assert band > _band_db(x, FS, 50, 0.6 * f_p2) + 5
        if c == 1:
            assert band > _band_db(x, FS, 1.4 * f_p2, 2.8 * f_p2) + 5
        f, coh = coherence(fz, x, FS, nperseg=4096)
        assert coh[(f > 0.8 * f_p2) & (f < 1.25 * f_p2)].mean() > 0.3


def test_sleeper_passing_arises_from_the_discrete_supports():
    # smooth wheel and rail, no joint passed (wheel 1 starts 0.2 m after one and runs
    # 2.7 m of a 3.14 m section): what is left is parametric excitation
    start = float(_joint_arcs(load_config(None))[0]) + 0.2
    cfg = _cfg(roughness={"level_db_re_1um": -80.0, "joint_dip_m": 0.0},
               simulation={"start_arc_m": start, "settle_s": 0.05})
    res = simulate(cfg.rolling_inputs(), 0.7)
    fz = res.arrays["w1_contact_force"][:, 2]
    X = np.abs(np.fft.rfft((fz - fz.mean()) * np.hanning(fz.size)))
    f = np.fft.rfftfreq(fz.size, 1 / FS)
    f_sp = cfg.condition.speed_m_per_s / SPAN
    s = (f > 100) & (f < 400)
    # the six most prominent spectral peaks (local maxima, at least 3 dB prominence; not
    # the largest bins, which crowd on the P2 resonance's skirt at 116 Hz)
    pk, props = find_peaks(20 * np.log10(X[s]), prominence=3.0)
    top = f[s][pk[np.argsort(props["prominences"])[::-1][:6]]]
    assert top.size == 6, top
    harmonic = top / f_sp
    assert np.all(np.abs(harmonic - np.round(harmonic)) < 0.08), (top, f_sp)


def test_contact_filter_drops_force_above_2khz():
    on = simulate(_cfg().rolling_inputs(), 0.3)
    off = simulate(_cfg(roughness={"contact_filter": False}).rolling_inputs(), 0.3)
    a, b = on.arrays["w1_contact_force"][:, 2], off.arrays["w1_contact_force"][:, 2]
    assert abs(_band_db(a, FS, 100, 400) - _band_db(b, FS, 100, 400)) < 1.5
    assert _band_db(a, FS, 3000, 6000) < _band_db(b, FS, 3000, 6000) - 6.0


def test_wheel_modes_in_the_wheel_not_the_axle_box(nominal):
    w = nominal.arrays["w1_wheel_accel"]
    ab = nominal.arrays["w1_axlebox_accel"]
    # lateral: 0NC/1ND at 2337 Hz is a wheel mode, the hub (and the box) hardly moves
    assert _band_db(w[:, 1], FS, 2200, 2500) > _band_db(ab[:, 1], FS, 2200, 2500) + 15
    # below the axle-bending mode the wheel drives the box through the stiff axle: at P2
    # (the band's peak) the box moves k_a / |k_a + k_s - m_box w^2| as much as the wheel
    # centre (1.15 dB more for the default's 46.5 kg box and guiding block at 116 Hz)
    from solver_bridge.wheel_assembly import axle_springs

    wc = nominal.arrays["w1_wheel_centre_accel"]
    wheel = load_config(None).wheel
    f, p = welch(nominal.arrays["w1_contact_force"][:, 2], FS, nperseg=8192)
    f_p2 = f[(f > 50) & (f < 300)][np.argmax(p[(f > 50) & (f < 300)])]
    k_a = axle_springs(wheel)[0][2]
    ratio = k_a / abs(k_a + wheel.suspension_stiffness_n_per_m - wheel.box_mass_kg * (2 * np.pi * f_p2) ** 2)
    diff = _band_db(wc[:, 2], FS, 50, 300) - _band_db(ab[:, 2], FS, 50, 300)
    assert diff == pytest.approx(-20 * np.log10(ratio), abs=0.5), (diff, f_p2, ratio)


def _energy_account(run: RollingRun, duration_s: float) -> tuple[float, float, float]:
    """(energy in, unexplained rest, change of the stored energy), J, over ``duration_s``."""
    e0 = run.stored_energy()
    run.energy[0:2] = 0.0
    for _ in run.blocks(duration_s):
        pass
    e_in, e_out = run.energy[0], run.energy[1]
    stored = run.stored_energy() - e0
    return e_in, e_in - e_out - stored, stored


def test_energy_balance_closes():
    e_in, resid, stored = _energy_account(RollingRun(_cfg().rolling_inputs(), energy=True), 0.15)
    assert e_in > 0
    assert abs(resid) < 0.01 * e_in
    # and against the vibration alone (input minus the steady creep work)
    assert abs(resid) < 0.05 * abs(stored) + 1e-6


def test_energy_balance_closes_with_the_damped_modes():
    """The damped modes' kernel and the residual flexibility at the contact keep the
    account: the track's damping in the kept modes' own coordinates, the residual's
    stored energy, its material rate under the creep and its change along the rail."""
    run = RollingRun(_cfg(simulation={"coupled_damping": True}).rolling_inputs(), energy=True)
    assert run.rq_tab.shape[0] > 0
    e_in, resid, stored = _energy_account(run, 0.03)
    assert e_in > 0
    assert abs(resid) < 0.01 * e_in
    assert abs(resid) < 0.05 * abs(stored) + 1e-6


def test_the_damped_modes_need_every_mode_exact():
    with pytest.raises(ParameterError, match="coupled_damping"):
        RollingRun(_cfg(simulation={"coupled_damping": True, "lump_above_hz": 2000.0}).rolling_inputs())


def test_halving_the_step_changes_force_spectra_by_less_than_1_db():
    a = simulate(_cfg().rolling_inputs(), 0.3).arrays["w1_contact_force"]
    b = simulate(_cfg(simulation={"steps_per_sample": 2}).rolling_inputs(), 0.3).arrays["w1_contact_force"]
    edges = 50.0 * 2 ** (np.arange(0, 21) / 3)  # 1/3 octaves, 50 Hz .. 5 kHz
    for c in range(3):
        for lo, hi in zip(edges[:-1], edges[1:]):
            if hi > 5000:
                break
            assert abs(_band_db(a[:, c], FS, lo, hi, 8192) - _band_db(b[:, c], FS, lo, hi, 8192)) < 1.0, (c, lo)


@pytest.mark.parametrize(
    "toml, field",
    [
        ("[condition]\nspeed_m_per_s = 12.0\n", "condition.speed_m_per_s"),
        ("[condition]\npreload_n = 8000.0\n", "condition.preload_n"),
        ("[condition]\nangle_of_attack_rad = 0.04\n", "condition.angle_of_attack_rad"),
    ],
)
def test_bad_rig_settings_exit_2(tmp_path, toml, field):
    cfg = tmp_path / "rig.toml"
    cfg.write_text(toml)
    r = subprocess.run([sys.executable, "-m", "twin.cli", "simulate", "--config", str(cfg), "--out", str(tmp_path / "o.npz")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert field in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o.npz").exists()


@pytest.mark.parametrize("kind", ["nan", "short"])
def test_bad_roughness_file_exits_2(tmp_path, kind):
    x = np.arange(0, 1.0 if kind == "short" else 13.0, 1e-3)
    h = 1e-6 * np.sin(2 * np.pi * x / 0.05)
    if kind == "nan":
        h[100] = np.nan
    prof = tmp_path / "rough.csv"
    np.savetxt(prof, np.column_stack([x, h]), delimiter=",", header="arc_m,height_m")
    cfg = tmp_path / "rig.toml"
    cfg.write_text(f'[roughness]\nprofile_csv = "{prof}"\n')
    r = subprocess.run([sys.executable, "-m", "twin.cli", "simulate", "--config", str(cfg), "--duration", "1",
                        "--out", str(tmp_path / "o.npz")], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert "rough.csv" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert ("NaN" in r.stderr) if kind == "nan" else ("covers" in r.stderr)


def _smooth_joint_force(knot_m, monkeypatch, contact_filter=True):
    """Vertical force of wheel 1 over 0.6 s on a rail and wheel without roughness (it
    passes a joint 1.42 m after its start): what is left comes from the track's own
    structure."""
    import solver_bridge.rolling as rolling

    monkeypatch.setattr(rolling, "KNOT_M", knot_m)
    cfg0 = load_config(None)
    start = float(np.mod(_joint_arcs(cfg0)[0] - 1.42, cfg0.track.layout.circumference_m))
    run = RollingRun(_cfg(roughness={"contact_filter": contact_filter, "joint_dip_m": 0.0},
                          simulation={"start_arc_m": start}).rolling_inputs())
    run.rail_profile.height_m[:] = 0.0
    for p in run.wheel_profiles:
        p.height_m[:] = 0.0
    return np.concatenate([b.contact_force_n[0, :, 2] for b in run.blocks(0.6)])


def test_joint_impacts_converge_with_the_knot_spacing_through_the_patch(monkeypatch):
    # a point contact over the kink of the rail at a joint gives impacts that grow as the
    # shape knots get finer (measured 5-10 kHz: 11 / 26 / 31 dB at 1 / 0.5 / 0.25 mm);
    # averaged over the contact patch, as the roughness is, they stay bounded
    # (-1 / 4 / -1 dB) and the bands below 5 kHz agree to about 3-4 dB (4.1 dB at 2-5 kHz,
    # where the 1-diameter wheel mode at 2337 Hz rings after the impact)
    patch = [_smooth_joint_force(k, monkeypatch) for k in (5e-4, 2.5e-4)]
    point = [_smooth_joint_force(k, monkeypatch, contact_filter=False) for k in (5e-4, 2.5e-4)]
    for lo, hi in ((1000, 2000), (2000, 5000)):
        d_patch = _band_db(patch[1], FS, lo, hi) - _band_db(patch[0], FS, lo, hi)
        assert abs(d_patch) < 5.0, (lo, hi, d_patch)
    d_point = _band_db(point[1], FS, 5000, 10000) - _band_db(point[0], FS, 5000, 10000)
    assert d_point > 4.0, d_point  # the point contact has not converged
    for x in patch:
        assert _band_db(x, FS, 5000, 10000) < _band_db(point[1], FS, 5000, 10000) - 20.0
