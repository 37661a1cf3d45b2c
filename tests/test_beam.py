"""Timoshenko beam elements against closed-form beam theory."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from solver_bridge.beam import bar_section, plane_bending, rigid_offset, timoshenko_beam


def timoshenko_ss_frequency(n: int, span_m: float, E: float, G: float, rho: float, A: float, I: float, kappa: float) -> float:
    """Lowest-branch frequency (Hz) of mode n of a simply supported Timoshenko beam."""
    k = n * np.pi / span_m
    kga = kappa * G * A
    a = rho * A * rho * I
    b = -(rho * A * (E * I * k * k + kga) + rho * I * kga * k * k)
    c = kga * k * k * (E * I * k * k + kga) - (kga * k) ** 2
    return float(np.sqrt((-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)) / (2 * np.pi))


def test_simply_supported_timoshenko_frequencies_converge_to_theory():
    """A pinned-pinned S7-like span (span = 2 rail heights: shear and rotary inertia matter)."""
    E, G, rho, A, I, kappa, L = 210e9, 210e9 / 2.6, 7850.0, 8.7e-4, 5.1e-7, 0.42, 0.125
    n_el = 24
    le = L / n_el
    K = np.zeros((2 * n_el + 2,) * 2)
    M = np.zeros_like(K)
    for e in range(n_el):
        k, m = plane_bending(le, E * I, kappa * G * A, rho * A, rho * I)
        d = slice(2 * e, 2 * e + 4)
        K[d, d] += k
        M[d, d] += m
    free = [i for i in range(K.shape[0]) if i not in (0, 2 * n_el)]
    w = np.sqrt(sla.eigh(K[np.ix_(free, free)], M[np.ix_(free, free)], eigvals_only=True))
    f_fe = w / (2 * np.pi)
    f1 = timoshenko_ss_frequency(1, L, E, G, rho, A, I, kappa)
    assert abs(f_fe[0] / f1 - 1) < 1e-3
    f_euler = (np.pi / L) ** 2 * np.sqrt(E * I / (rho * A)) / (2 * np.pi)
    assert f1 < 0.6 * f_euler, "at a span of two rail heights shear and rotary inertia halve the frequency"


def test_beam_stiffness_is_symmetric_and_has_six_rigid_modes():
    K, M = timoshenko_beam(0.05, 210e9, 80e9, 7850, 8.7e-4, 5e-7, 6.6e-8, 2.5e-8, 0.45, 0.42, -0.015)
    assert np.allclose(K, K.T, atol=1e-6 * np.abs(K).max())
    ev = np.linalg.eigvalsh(K)
    assert np.sum(np.abs(ev) < 1e-8 * ev.max()) == 6
    assert np.all(np.linalg.eigvalsh(M) > 0)


def test_shear_centre_offset_couples_lateral_force_and_twist():
    """A lateral force through the centroid (above the shear centre) twists the rail."""
    def tip_twist(e_z: float) -> float:
        K, _ = timoshenko_beam(0.5, 210e9, 80e9, 7850, 8.7e-4, 5e-7, 6.6e-8, 2.5e-8, 0.45, 0.42, e_z)
        free = np.arange(6, 12)  # clamp node 1
        f = np.zeros(6)
        f[1] = 1000.0  # lateral tip force at the centroid
        u = np.linalg.solve(K[np.ix_(free, free)], f)
        return float(u[3])

    assert abs(tip_twist(0.0)) < 1e-12
    twist = tip_twist(-0.0157)
    # the force acts 15.7 mm above the shear centre: torque about x = r x F = -F * 0.0157,
    # twist = T L / (G J)
    assert np.isclose(twist, -1000.0 * 0.0157 * 0.5 / (80e9 * 2.5e-8), rtol=1e-6)


def test_rigid_offset_is_small_rotation_cross_product():
    r = np.array([0.01, -0.02, 0.03])
    theta = np.array([1e-3, -2e-3, 5e-4])
    u = np.concatenate([np.zeros(3), theta])
    assert np.allclose(rigid_offset(r) @ u, np.cross(theta, r))


def test_warping_constant_of_a_thin_i_section_matches_thin_walled_theory():
    """Doubly symmetric I: I_w = t_f b^3 h^2 / 24 (h between flange mid-planes)."""
    from solver_bridge.rail_section import section_properties

    b, tf, tw, H = 0.05, 0.004, 0.003, 0.06
    y1, z1 = b / 2, tf
    outline = np.array([
        (-y1, 0), (y1, 0), (y1, tf), (tw / 2, tf), (tw / 2, H - tf), (y1, H - tf), (y1, H),
        (-y1, H), (-y1, H - tf), (-tw / 2, H - tf), (-tw / 2, tf), (-y1, tf),
    ])
    p = section_properties(outline, grid_m=2.5e-4)
    h = H - tf
    iw_thin = tf * b**3 * h**2 / 24
    assert abs(p.warping_constant_m6 / iw_thin - 1) < 0.1
    assert abs(p.shear_centre_height_m - H / 2) < 5e-4


def _free_free_bending_hz(section, length_m: float, n_el: int = 30) -> float:
    """Lowest vertical free-free bending of a straight steel bar of ``section`` (plane
    Timoshenko elements)."""
    E, G, rho = 210e9, 210e9 / 2.6, 7850.0
    le = length_m / n_el
    K = np.zeros((2 * n_el + 2,) * 2)
    M = np.zeros_like(K)
    for e in range(n_el):
        k, m = plane_bending(le, E * section.i_vertical_m4, section.kappa_vertical * G * section.area_m2,
                             rho * section.area_m2, rho * section.i_vertical_m4)
        d = slice(2 * e, 2 * e + 4)
        K[d, d] += k
        M[d, d] += m
    w2 = sla.eigh(K, M, eigvals_only=True)
    return float(np.sqrt(w2[2]) / (2 * np.pi))  # two rigid-body modes first


def test_bar_section_solid_and_tube_limits():
    b, h = 0.06, 0.022
    solid = bar_section(b, h, 0.0, 0.3)
    assert np.isclose(solid.area_m2, b * h) and np.isclose(solid.i_vertical_m4, b * h**3 / 12)
    assert np.isclose(solid.i_horizontal_m4, h * b**3 / 12)
    # a wall that nearly fills the section is the solid bar
    full = bar_section(b, h, 0.5 * h * (1 - 1e-9), 0.3)
    assert np.isclose(full.area_m2, solid.area_m2, rtol=1e-6)
    assert np.isclose(full.i_vertical_m4, solid.i_vertical_m4, rtol=1e-6)
    # thin wall: the flanges' parallel-axis term and the webs' own bending
    t = 0.001
    thin = bar_section(b, h, t, 0.3)
    hm, bm = h - t, b - t
    i_thin = 2 * bm * t * (hm / 2) ** 2 + 2 * t * hm**3 / 12
    assert abs(thin.i_vertical_m4 / i_thin - 1) < 0.05
    # Bredt: J = 4 A_m^2 t / perimeter
    assert np.isclose(thin.torsion_m4, 4 * (bm * hm) ** 2 * t / (2 * (bm + hm)))
    assert 0 < thin.kappa_vertical < thin.kappa_horizontal < solid.kappa_vertical


def test_tube_sleeper_bends_higher_than_the_solid_bar_of_its_mass():
    """The tube sets a sleeper's mass apart from its bending: at the mass of a solid 60 x 7.6 mm bar a
    3 mm tube 60 x 22 mm bends about twice as high (Euler-Bernoulli's free-free beam, less the
    tube's shear)."""
    L = 0.34
    tube = bar_section(0.06, 0.022, 0.003, 0.3)
    solid = bar_section(0.06, tube.area_m2 / 0.06, 0.0, 0.3)
    assert np.isclose(tube.area_m2, solid.area_m2)
    f_tube, f_solid = _free_free_bending_hz(tube, L), _free_free_bending_hz(solid, L)
    euler = lambda s: 4.7300**2 / (2 * np.pi * L**2) * np.sqrt(210e9 * s.i_vertical_m4 / (7850 * s.area_m2))
    assert abs(f_solid / euler(solid) - 1) < 0.02
    # the tube's thin webs carry the shear (kappa 0.29): Timoshenko's shear lowers it a few per cent
    assert 0.92 < f_tube / euler(tube) < 0.99
    assert f_tube / f_solid > 1.9
