"""The ring-track FE model against hand calculations and beam theory."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from solver_bridge.frf import (
    energy_shares,
    forced_response,
    frequency_grid,
    hammer,
    hammer_vectors,
    point_receptance,
)
from solver_bridge.modes import craig_bampton_modes, eigen_slices
from solver_bridge.track_model import assemble
from solver_bridge.track_parameters import Layout, TrackParameters
from test_beam import timoshenko_ss_frequency


def _all_clipped(p: TrackParameters) -> TrackParameters:
    return p.with_clips(tuple(range(1, p.layout.n_sleepers + 1)))


def test_static_point_stiffness_matches_winkler_beam():
    """Rail on smeared supports (fastening and pad in series per sleeper, rigid sleeper):
    w/F = beta / (2 k_f) with beta = (k_f / 4EI)^(1/4) (Hetenyi's beam on elastic
    foundation), plus the Timoshenko shear deflection of the decaying shear force,
    integral of (F/2) e^(-beta x) cos(beta x) / (kappa G A) dx = F / (4 beta kappa G A)."""
    base = TrackParameters()
    p = _all_clipped(replace(base, sleeper=replace(base.sleeper, height_m=0.12)))
    model = assemble(p)
    b = hammer_vectors(model, "z", p.layout.sensor_sleeper)
    u = spla.spsolve(model.stiffness().tocsc(), -b)
    k_fe = 1.0 / abs(b @ u)
    span = p.layout.circumference_m / p.layout.n_sleepers
    k_seat = 1.0 / (1.0 / p.fastening.clipped.k_z_n_per_m + 1.0 / p.pad.spring.k_z_n_per_m)
    k_f = k_seat / span
    ei = p.material.youngs_modulus_pa * p.rail.i_vertical_m4
    beta = (k_f / (4 * ei)) ** 0.25
    kga = p.rail.shear_coeff_vertical * p.material.shear_modulus_pa * p.rail.area_m2
    k_hand = 1.0 / (beta / (2 * k_f) + 1.0 / (4 * beta * kga))
    assert abs(k_fe / k_hand - 1) < 0.05, (k_fe, k_hand)


def _pinned_pinned_hz(n_sleepers: int) -> tuple[float, float]:
    base = TrackParameters()
    p = _all_clipped(replace(base, layout=replace(Layout(), n_sleepers=n_sleepers, sensor_sleeper=10, clipped_sleepers=(1,))))
    model = assemble(p)
    node = int(model.mesh.rail_node_at_sleeper[9]) + p.mesh.rail_elements_per_span // 2  # mid-span
    b = model.point_vector(node, model.rail_point_offset("head"), np.array([0.0, 0.0, 1.0]))
    f = frequency_grid(3500.0, 10000.0, 260)
    r = np.abs(point_receptance(model, b, b, f))
    span = p.layout.circumference_m / n_sleepers
    return float(f[np.argmax(r)]), span


def test_pinned_pinned_frequency_scales_with_span_as_timoshenko_theory():
    """Mid-span receptance peaks at the pinned-pinned resonance (wavelength two spans);
    its shift with the span follows the simply supported Timoshenko beam."""
    f100, s100 = _pinned_pinned_hz(100)
    f115, s115 = _pinned_pinned_hz(115)
    r = TrackParameters().rail
    args = (210e9, 210e9 / 2.6, 7850.0, r.area_m2, r.i_vertical_m4, r.shear_coeff_vertical)
    t100 = timoshenko_ss_frequency(1, s100, *args)
    t115 = timoshenko_ss_frequency(1, s115, *args)
    assert f115 > f100 * 1.15
    assert abs((f115 / f100) / (t115 / t100) - 1) < 0.04
    assert abs(f100 / t100 - 1) < 0.08


def _fastening_resonance_hz(p: TrackParameters) -> float:
    """Frequency of the vertical peak with the largest fastening strain-energy share."""
    model = assemble(p)
    res = hammer(model, "z", fmin_hz=1200.0, fmax_hz=4500.0, n_freq=220)
    best = max(res.peaks, key=lambda pk: pk.energy_shares["fastening_clipped"] + pk.energy_shares["fastening_unclipped"])
    return best.f_hz


def test_removing_clips_lowers_the_rail_resonance():
    base = TrackParameters()
    f_all = _fastening_resonance_hz(_all_clipped(base))
    f_rig = _fastening_resonance_hz(base)  # clips every 3-4 sleepers
    assert f_rig < 0.9 * f_all, (f_rig, f_all)


def test_full_track_resonance_energy_is_in_the_pads(default_model):
    """The lowest vertical mode with strong drive-point participation at the sensor:
    rail and sleepers move in phase on the pads, which hold most of the strain energy."""
    m = default_model
    b = hammer_vectors(m, "z", 75)
    lam, phi = spla.eigsh(m.stiffness(), k=30, M=m.mass(), sigma=(2 * np.pi * 400.0) ** 2)
    part = (b @ phi) ** 2
    i = int(np.argmax(part))
    x = phi[:, i].astype(complex)
    shares = energy_shares(m, x)
    assert 300 < np.sqrt(lam[i]) / (2 * np.pi) < 520
    assert shares["pad"] > 0.6
    assert shares["pad"] > 3 * (shares["fastening_clipped"] + shares["fastening_unclipped"])


def test_condensed_frf_equals_full_solve(default_model):
    m = default_model
    b = hammer_vectors(m, "y", 75)
    f = np.array([250.0, 1234.0, 6100.0])
    cond = point_receptance(m, b, b, f)
    full = np.array([b @ forced_response(m, b, fr) for fr in f])
    assert np.allclose(cond, full, rtol=1e-9, atol=0)


def test_craig_bampton_modes_match_full_model():
    p = replace(TrackParameters(), layout=replace(Layout(), n_sleepers=40, sensor_sleeper=20, clipped_sleepers=(1, 5, 9, 20)))
    m = assemble(replace(p, joints=replace(p.joints, arc_positions_from_sensor_m=(0.0625, 2.5625))))
    lam_cb, _ = craig_bampton_modes(m, 1500.0)
    lam_full, _ = eigen_slices(m, 1500.0)
    assert len(lam_cb) == len(lam_full)
    assert np.max(np.abs(np.sqrt(lam_cb / lam_full) - 1)) < 1e-4


def test_joints_break_the_ring_comb(default_model):
    """Soft joints change the vertical response near the sensor; a perfect ring does not
    see them (check that the joints are live model features, not decoration)."""
    base = TrackParameters()
    stiff = replace(base, joints=replace(base.joints, bending_vertical_nm_per_rad=1e9, shear_vertical_n_per_m=1e11))
    f = frequency_grid(450.0, 900.0, 40)
    m_soft = default_model
    m_stiff = assemble(stiff)
    b1 = hammer_vectors(m_soft, "z", 75)
    b2 = hammer_vectors(m_stiff, "z", 75)
    r1 = np.abs(point_receptance(m_soft, b1, b1, f))
    r2 = np.abs(point_receptance(m_stiff, b2, b2, f))
    assert np.max(np.abs(np.log(r1 / r2))) > 0.05


def test_low_memory_and_two_level_mode_solvers_give_the_same_modes():
    from dataclasses import replace

    from solver_bridge.modes import craig_bampton_modes
    from solver_bridge.track_model import assemble
    from solver_bridge.track_parameters import TrackParameters

    p = TrackParameters()
    model = assemble(replace(p, mesh=replace(p.mesh, rail_elements_per_span=2, sleeper_elements=4)))
    # sections=1: the one-level solve, by divide and conquer and on a value window
    l1, p1 = craig_bampton_modes(model, 3000.0, sections=1)
    l2, p2 = craig_bampton_modes(model, 3000.0, low_memory=True, sections=1)
    assert l1.size == l2.size > 100
    assert np.allclose(np.sqrt(l2), np.sqrt(l1), rtol=1e-8)
    M = model.mass()
    assert np.allclose(p2.T @ (M @ p2), np.eye(l2.size), atol=1e-9)
    # the default, two levels (the ring cut into arcs): the same modes, M-orthonormal too
    l3, p3 = craig_bampton_modes(model, 3000.0)
    assert l3.size == l1.size
    assert np.max(np.abs(np.sqrt(l3 / l1) - 1)) < 5e-4
    assert np.allclose(p3.T @ (M @ p3), np.eye(l3.size), atol=1e-8)


def test_split_rail_partitions_the_section_and_its_flanges_give_the_warping():
    """Head and foot parts (cut at mid-web) add up to the whole S7: area, lateral and
    (with the parallel-axis terms) vertical second moments exactly; their lateral bending
    about the two shear centres is the rail's warping (two-flange I_w = h^2 I_u I_l /
    (I_u + I_l)) within 2 % of the section's own warping function."""
    from solver_bridge.rail_section import s7_properties, s7_split

    whole, sp = s7_properties(), s7_split()
    u, lo = sp.upper, sp.lower
    area = u.area_m2 + lo.area_m2
    zc = (u.area_m2 * u.centroid_height_m + lo.area_m2 * lo.centroid_height_m) / area
    i_v = u.i_vertical_m4 + lo.i_vertical_m4 + u.area_m2 * (u.centroid_height_m - zc) ** 2 \
        + lo.area_m2 * (lo.centroid_height_m - zc) ** 2
    assert np.isclose(area, whole.area_m2, rtol=1e-9)
    assert np.isclose(zc, whole.centroid_height_m, rtol=1e-9)
    assert np.isclose(i_v, whole.i_vertical_m4, rtol=1e-9)
    assert np.isclose(u.i_lateral_m4 + lo.i_lateral_m4, whole.i_lateral_m4, rtol=1e-9)
    h = u.shear_centre_height_m - lo.shear_centre_height_m
    iw_two_flange = h * h * u.i_lateral_m4 * lo.i_lateral_m4 / (u.i_lateral_m4 + lo.i_lateral_m4)
    assert abs(iw_two_flange / whole.warping_constant_m6 - 1) < 0.02


@pytest.mark.slow
def test_flexible_web_keeps_the_vertical_and_frees_the_head_laterally():
    """With the web as a plate between head and foot beams (tied in the vertical plane),
    the vertical receptance over sleeper 75 is the single beam's: its resonances of at
    least 3 dB prominence within 1.5 %, the median level within 0.3 dB (150 Hz-3 kHz);
    while the gauge-face receptance is higher at low frequency: the head sways and rolls
    on the 5.9 mm web over a clamped foot, which a rigid section cannot."""
    from scipy.signal import find_peaks

    base = TrackParameters()
    flex = replace(base, rail=replace(base.rail, flexible_web=True))
    f = frequency_grid(150.0, 3000.0, 200)
    out = {}
    for name, p in (("beam", base), ("web", flex)):
        model = assemble(p)
        assert model.mesh.n_rail_beams == (2 if name == "web" else 1)
        for d in ("z", "y"):
            b = hammer_vectors(model, d, p.layout.sensor_sleeper)
            out[name, d] = 20 * np.log10(np.abs(point_receptance(model, b, b, f[:1] if d == "y" else f)))
    peaks = {k: f[find_peaks(out[k, "z"], prominence=3.0)[0]] for k in ("beam", "web")}
    assert len(peaks["beam"]) >= 2 and len(peaks["beam"]) == len(peaks["web"]), peaks
    assert np.all(np.abs(peaks["web"] / peaks["beam"] - 1) < 0.015), peaks
    assert np.median(np.abs(out["web", "z"] - out["beam", "z"])) < 0.3
    static_y = out["web", "y"][0] - out["beam", "y"][0]
    assert static_y > 1.0, static_y
