"""Tests of the numerically derived rail cross-section properties."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver_bridge.rail_section import (
    SectionProperties,
    _rasterise,
    _shear_fields,
    s7_outline,
    s7_properties,
    section_properties,
)


def _rectangle(width_m: float, height_m: float) -> np.ndarray:
    """Counter-clockwise rectangle, foot at z = 0, centred on y = 0."""
    b, h = width_m / 2.0, height_m
    return np.array([[-b, 0.0], [b, 0.0], [b, h], [-b, h]])


def _exact_rectangle_j(a: float, b: float, terms: int = 200) -> float:
    """Saint-Venant J of an a x b rectangle (series solution), m^4."""
    a, b = max(a, b), min(a, b)
    s = sum(math.tanh(n * math.pi * a / (2.0 * b)) / n**5 for n in range(1, 2 * terms, 2))
    return a * b**3 / 3.0 * (1.0 - 192.0 / math.pi**5 * (b / a) * s)


def _cowper_rectangle(nu: float) -> float:
    return 10.0 * (1.0 + nu) / (12.0 + 11.0 * nu)


def test_rectangle_area_and_second_moments_exact() -> None:
    b, h = 0.02, 0.06
    for outline in (_rectangle(b, h), _rectangle(b, h)[::-1]):  # either orientation
        p = section_properties(outline)
        assert p.area_m2 == pytest.approx(b * h, rel=1e-12)
        assert p.i_vertical_m4 == pytest.approx(b * h**3 / 12.0, rel=1e-12)
        assert p.i_lateral_m4 == pytest.approx(h * b**3 / 12.0, rel=1e-12)
        assert p.polar_moment_m4 == pytest.approx(b * h * (b * b + h * h) / 12.0, rel=1e-12)
        assert p.centroid_height_m == pytest.approx(h / 2.0, rel=1e-12)
        assert p.height_m == pytest.approx(h) and p.head_top_height_m == pytest.approx(h)
        assert p.head_width_m == pytest.approx(b) and p.foot_width_m == pytest.approx(b)


@pytest.mark.parametrize("width_m, height_m", [(0.02, 0.06), (0.0201, 0.0603), (0.03, 0.03)])
def test_rectangle_torsion_constant_matches_series(width_m: float, height_m: float) -> None:
    # The second case is not aligned with the grid (staircase boundary).
    p = section_properties(_rectangle(width_m, height_m))
    assert p.torsion_constant_m4 == pytest.approx(_exact_rectangle_j(width_m, height_m), rel=0.02)


@pytest.mark.parametrize("width_m, height_m", [(0.02, 0.06), (0.03, 0.03)])
def test_rectangle_shear_coefficient_matches_cowper(width_m: float, height_m: float) -> None:
    nu = 0.3
    p = section_properties(_rectangle(width_m, height_m), nu=nu)
    # Force along the depth (vertical); for the square both directions.
    assert p.shear_coeff_vertical == pytest.approx(_cowper_rectangle(nu), rel=0.05)
    if width_m == height_m:
        assert p.shear_coeff_lateral == pytest.approx(p.shear_coeff_vertical, rel=1e-6)


def test_rectangle_shear_coefficient_is_five_sixths_without_poisson_effect() -> None:
    # nu = 0: the elementary parabolic shear stress is exact and kappa = 5/6.
    p = section_properties(_rectangle(0.03, 0.02), nu=0.0)
    assert p.shear_coeff_vertical == pytest.approx(5.0 / 6.0, rel=0.005)
    assert p.shear_coeff_lateral == pytest.approx(5.0 / 6.0, rel=0.005)


@pytest.mark.parametrize("side_ratio, edge, centre", [(0.5, 1.033, 0.983), (1.0, 1.126, 0.940), (2.0, 1.396, 0.856)])
def test_flexure_stresses_match_timoshenko_goodier(side_ratio: float, edge: float, centre: float) -> None:
    # Rectangle of width b = side_ratio * h under a vertical shear force, nu = 0.25:
    # shear stress on the neutral axis at the side and in the middle, divided by the
    # elementary 3V/(2A) (Timoshenko & Goodier, Theory of Elasticity).
    h = 0.02
    r = _rasterise(_rectangle(side_ratio * h, h), h / 80.0)
    f = _shear_fields(r, 0.25)
    force = float(np.sum(f.tau_v.tz)) * r.h**2
    tau_ref = 1.5 * force / r.area
    on_axis = np.abs(f.z_zf) < 1e-9 * h
    y, tz = f.y_zf[on_axis], f.tau_v.tz[on_axis]
    assert force == pytest.approx(1.0, rel=1e-9)
    assert tz[np.argmax(np.abs(y))] / tau_ref == pytest.approx(edge, rel=0.01)
    assert tz[np.argmin(np.abs(y))] / tau_ref == pytest.approx(centre, rel=0.01)


def test_doubly_symmetric_shear_centre_at_centroid() -> None:
    b, tf, tw, h = 0.03, 0.005, 0.004, 0.05  # I-section
    i_section = np.array(
        [
            [-b / 2, 0], [b / 2, 0], [b / 2, tf], [tw / 2, tf], [tw / 2, h - tf], [b / 2, h - tf],
            [b / 2, h], [-b / 2, h], [-b / 2, h - tf], [-tw / 2, h - tf], [-tw / 2, tf], [-b / 2, tf],
        ]
    )
    for outline, height in ((_rectangle(0.02, 0.06), 0.06), (i_section, h)):
        p = section_properties(outline)
        assert abs(p.shear_centre_height_m - p.centroid_height_m) < 1e-3 * height


def test_tee_shear_centre_lies_towards_the_flange() -> None:
    # Inverted T (wide flange at the bottom, like a rail foot): thin-walled theory puts
    # the shear centre at the flange, far below the centroid.
    tf = 0.005
    tee = np.array(
        [[-0.025, 0], [0.025, 0], [0.025, tf], [0.003, tf], [0.003, 0.06], [-0.003, 0.06], [-0.003, tf], [-0.025, tf]]
    )
    p = section_properties(tee)
    assert 0.0 < p.shear_centre_height_m < 2.0 * tf < p.centroid_height_m


def test_s7_outline_is_a_closed_ccw_symmetric_polygon() -> None:
    pts = s7_outline()
    assert pts.ndim == 2 and pts.shape[1] == 2
    assert not np.allclose(pts[0], pts[-1])
    y, z = pts[:, 0], pts[:, 1]
    signed_area = 0.5 * np.sum(y * np.roll(z, -1) - np.roll(y, -1) * z)
    assert signed_area > 0.0  # counter-clockwise
    assert z.min() == pytest.approx(0.0) and z.max() == pytest.approx(0.065)
    assert y.min() == pytest.approx(-0.025) and y.max() == pytest.approx(0.025)
    mirrored = {(round(-a, 9), round(c, 9)) for a, c in pts}
    assert mirrored == {(round(a, 9), round(c, 9)) for a, c in pts}


def test_s7_properties() -> None:
    p = s7_properties()
    assert isinstance(p, SectionProperties)
    assert s7_properties() is p  # cached
    assert 8.4e-4 <= p.area_m2 <= 9.0e-4
    assert 6.6 <= p.mass_per_length_kg_m() <= 7.1
    assert p.mass_per_length_kg_m(7800.0) == pytest.approx(7800.0 * p.area_m2)
    assert 44e-8 <= p.i_vertical_m4 <= 56e-8
    assert 5.5e-8 <= p.i_lateral_m4 <= 8.5e-8
    assert p.polar_moment_m4 == pytest.approx(p.i_vertical_m4 + p.i_lateral_m4)
    assert 0.025 <= p.centroid_height_m <= 0.035
    assert 0.0 < p.shear_centre_height_m < p.centroid_height_m
    assert 0.2 < p.shear_coeff_vertical < 0.9
    assert 0.2 < p.shear_coeff_lateral < 0.9
    assert p.height_m == pytest.approx(0.065) and p.head_top_height_m == pytest.approx(0.065)
    assert p.head_width_m == pytest.approx(0.025) and p.foot_width_m == pytest.approx(0.05)
    # Plausibility of J: head, web and foot as separate rectangles give about 2 cm^4.
    assert 1e-8 < p.torsion_constant_m4 < 4e-8
    # Warping: head (25 x ~15 mm) and foot (50 x ~5 mm) as flanges ~50 mm apart give
    # I_w ~ h^2 I_head I_foot / (I_head + I_foot) ~ 3.7e-11 m^6.
    assert 2.5e-11 < p.warping_constant_m6 < 4.5e-11


def test_s7_grid_refinement() -> None:
    coarse = s7_properties()
    fine = section_properties(s7_outline(), grid_m=1.25e-4)
    assert fine.torsion_constant_m4 == pytest.approx(coarse.torsion_constant_m4, rel=0.03)
    assert fine.shear_centre_height_m == pytest.approx(coarse.shear_centre_height_m, rel=0.03)
    assert fine.shear_coeff_vertical == pytest.approx(coarse.shear_coeff_vertical, rel=0.03)
    assert fine.shear_coeff_lateral == pytest.approx(coarse.shear_coeff_lateral, rel=0.03)
    assert fine.warping_constant_m6 == pytest.approx(coarse.warping_constant_m6, rel=0.03)


def test_invalid_input_is_rejected() -> None:
    with pytest.raises(ValueError):
        section_properties(np.zeros((2, 2)))
    with pytest.raises(ValueError):
        section_properties(_rectangle(0.02, 0.06), nu=0.5)
    with pytest.raises(ValueError):
        section_properties(_rectangle(0.02, 0.06), grid_m=0.0)
    with pytest.raises(ValueError):  # far too coarse
        section_properties(_rectangle(0.02, 0.06), grid_m=0.02)
    angle = math.radians(30.0)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    with pytest.raises(ValueError, match="principal"):
        section_properties(_rectangle(0.02, 0.06) @ rot.T)
