"""Wheel-rail contact: Hertz normal contact and Shen-Hedrick-Elkins creep forces.

Normal: non-linear Hertz, ``N = C_H * delta**1.5`` for a penetration ``delta`` > 0 and
zero otherwise (loss of contact). The contact constant and the patch semi-axes come
from the principal curvatures: wheel rolling radius in the rolling plane (the tread is
cylindrical) and the rail crown radius across the rail.

Tangential: Kalker's linear theory (coefficients c11, c22, c23 from Kalker's table,
Poisson 0.25) with the Shen-Hedrick-Elkins saturation to ``mu * N``. Chosen because it
is smooth (Newton-friendly in the implicit contact step), costs a few flops per step,
and is the standard in multibody codes for exactly this regime (small creepage, one
elliptic patch). FASTSIM would add the stick/slip distribution, which this study never
measures. Spin creepage is zero here - a cylindrical tread on a crowned head with no
rail inclination has zero contact angle - but the c23 terms are kept so a conical
tread or inclination would enter correctly.

Sign convention (forces on the wheel): creepage = slip velocity of the wheel's
material at the contact over the rolling speed; the creep force opposes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq
from scipy.special import ellipe, ellipk

# Kalker (1967), Poisson 0.25: rows g = a/b (a along rolling), c11, c22, c23.
_KALKER_G = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0,
                      1 / 0.9, 1 / 0.8, 1 / 0.7, 1 / 0.6, 1 / 0.5, 1 / 0.4, 1 / 0.3, 1 / 0.2, 1 / 0.1])
_KALKER_C11 = np.array([2.51, 2.59, 2.68, 2.78, 2.88, 2.98, 3.09, 3.19, 3.29, 3.40,
                        3.51, 3.65, 3.82, 4.06, 4.37, 4.84, 5.57, 6.96, 10.7])
_KALKER_C22 = np.array([2.31, 2.41, 2.52, 2.63, 2.75, 2.88, 3.01, 3.14, 3.27, 3.40,
                        3.53, 3.72, 3.95, 4.26, 4.66, 5.29, 6.23, 8.19, 13.3])
_KALKER_C23 = np.array([0.334, 0.483, 0.607, 0.720, 0.827, 0.930, 1.03, 1.13, 1.23, 1.33,
                        1.44, 1.59, 1.77, 2.01, 2.33, 2.81, 3.59, 5.01, 8.80])


def kalker_coefficients(a_over_b: float) -> tuple[float, float, float]:
    """Kalker's c11, c22, c23 for the semi-axis ratio a/b (log-interpolated table)."""
    lg = np.log(_KALKER_G)
    x = math.log(min(max(a_over_b, 0.1), 10.0))
    return (float(np.interp(x, lg, _KALKER_C11)), float(np.interp(x, lg, _KALKER_C22)),
            float(np.interp(x, lg, _KALKER_C23)))


@dataclass(frozen=True)
class HertzPatch:
    """Hertz solution at one normal load: semi-axes a (rolling), b (lateral), m;
    approach delta, m; peak pressure, Pa; and the contact constant C_H (N/m^1.5)."""

    a_m: float
    b_m: float
    delta_m: float
    p0_pa: float
    c_hertz: float


def _eccentricity_relation(e2: float) -> float:
    """(B/A) as a function of e^2 = 1 - (a_small/a_large)^2 (Hertz, elliptic integrals)."""
    k = ellipk(e2)
    e = ellipe(e2)
    return ((1.0 / (1.0 - e2)) * e - k) / (k - e)


def hertz_patch(
    normal_load_n: float,
    wheel_radius_m: float,
    rail_crown_radius_m: float,
    youngs_modulus_pa: float = 210e9,
    poisson: float = 0.3,
) -> HertzPatch:
    """Hertz contact of a cylindrical wheel (rolling radius) on a crowned rail head.

    Curvatures: A = 1/(2 R_wheel) in the rolling plane, B = 1/(2 R_crown) across.
    The semi-axis along the smaller curvature is the larger one.
    """
    if normal_load_n <= 0:
        raise ValueError("normal_load_n must be positive")
    e_star = youngs_modulus_pa / (2.0 * (1.0 - poisson**2))  # same material on both sides
    A, B = 0.5 / wheel_radius_m, 0.5 / rail_crown_radius_m
    big, small = max(A, B), min(A, B)
    ratio = small / big  # = (a_small/a_large)^2-type shape ratio, solved for e below
    if abs(ratio - 1.0) < 1e-9:
        e2 = 0.0
    else:
        e2 = brentq(lambda s: _eccentricity_relation(s) - 1.0 / ratio, 1e-12, 1 - 1e-12)
    k, e = ellipk(e2), ellipe(e2)
    # Johnson, Contact Mechanics (1985) 4.2: the large semi-axis lies along the smaller
    # curvature; a_l^3 = 3 P (K - E) / (2 pi E* A_small e^2), -> 3 P R / (4 E*) for a circle
    k_minus_e_over_e2 = (k - e) / e2 if e2 > 1e-10 else math.pi / 4.0
    c_large = (3.0 * normal_load_n * k_minus_e_over_e2 / (2.0 * math.pi * e_star * small)) ** (1.0 / 3.0)
    c_small = c_large * math.sqrt(1.0 - e2)
    p0 = 3.0 * normal_load_n / (2.0 * math.pi * c_large * c_small)
    delta = p0 * c_small * k / e_star
    if A >= B:  # wheel curvature larger: the short axis lies along rolling
        a, b = c_small, c_large
    else:
        a, b = c_large, c_small
    return HertzPatch(a, b, delta, p0, normal_load_n / delta**1.5)


@dataclass(frozen=True)
class CreepLaw:
    """Linear creep coefficients (N) for one patch and the saturation limit."""

    f11: float
    f22: float
    f23: float  # N m
    f33: float  # N m^2
    mu: float


def creep_law(patch: HertzPatch, shear_modulus_pa: float, mu: float, reduction: float = 1.0) -> CreepLaw:
    """Kalker coefficients G a b c_ij, scaled by ``reduction`` (the initial-slope
    reduction of real, contaminated surfaces; 1 = Kalker's clean contact)."""
    c11, c22, c23 = kalker_coefficients(patch.a_m / patch.b_m)
    ab = patch.a_m * patch.b_m
    g = shear_modulus_pa * reduction
    return CreepLaw(g * ab * c11, g * ab * c22, g * ab**1.5 * c23, g * ab**2 * 0.0, mu)


def she_saturation(fx_lin: float, fy_lin: float, limit_n: float) -> float:
    """Shen-Hedrick-Elkins factor that scales the linear creep forces to the saturated ones."""
    fr = math.hypot(fx_lin, fy_lin)
    if fr < 1e-12 or limit_n <= 0.0:
        return 0.0 if limit_n <= 0.0 else 1.0
    u = fr / limit_n
    if u < 3.0:
        sat = limit_n * (u - u * u / 3.0 + u**3 / 27.0)
    else:
        sat = limit_n
    return sat / fr


def creep_forces(law: CreepLaw, normal_n: float, nu_x: float, nu_y: float, spin_per_m: float = 0.0) -> NDArray[np.float64]:
    """Creep forces (Fx, Fy) on the wheel for creepages nu_x, nu_y and spin (1/m)."""
    fx = -law.f11 * nu_x
    fy = -law.f22 * nu_y - law.f23 * spin_per_m
    s = she_saturation(fx, fy, law.mu * max(normal_n, 0.0))
    return np.array([s * fx, s * fy])
