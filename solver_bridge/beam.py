"""3D Timoshenko beam and spring elements: local matrices as pure functions.

Local DOF order per node: (u, v, w, theta_x, theta_y, theta_z) -- translations along and
rotations about the element axes x (beam axis), y, z. A 12x12 element matrix couples
node 1 then node 2.

Bending uses the shear-deformable ("interdependent interpolation") element of
Przemieniecki / Friedman & Kosmatka (1993): exact static stiffness, consistent mass
with translational and rotary inertia. The shear centre may sit off the centroid
(vertical offset ``e_z``): then lateral shear and bending act on the shear-centre line
(v_s = v - e_z * theta_x) while inertia acts at the centroid, which is what couples
lateral bending and torsion of a flat-bottom rail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def plane_bending(
    length_m: float, ei_nm2: float, kga_n: float, rho_a_kg_m: float, rho_i_kg_m: float
) -> tuple[Array, Array]:
    """Stiffness and mass of a Timoshenko beam bending in one plane.

    DOFs ``(w1, s1, w2, s2)`` with ``s`` the rotation in the slope sense (s = dw/dx for
    a slender beam). Returns ``(K, M)``, 4x4.
    """
    L = length_m
    phi = 12.0 * ei_nm2 / (kga_n * L * L)
    d = 1.0 + phi
    k = ei_nm2 / (d * L**3) * np.array(
        [
            [12.0, 6 * L, -12.0, 6 * L],
            [6 * L, (4 + phi) * L * L, -6 * L, (2 - phi) * L * L],
            [-12.0, -6 * L, 12.0, -6 * L],
            [6 * L, (2 - phi) * L * L, -6 * L, (4 + phi) * L * L],
        ]
    )
    p2 = phi * phi
    m11 = 13 / 35 + 7 * phi / 10 + p2 / 3
    m12 = (11 / 210 + 11 * phi / 120 + p2 / 24) * L
    m13 = 9 / 70 + 3 * phi / 10 + p2 / 6
    m14 = -(13 / 420 + 3 * phi / 40 + p2 / 24) * L
    m22 = (1 / 105 + phi / 60 + p2 / 120) * L * L
    m24 = -(1 / 140 + phi / 60 + p2 / 120) * L * L
    mt = rho_a_kg_m * L / (d * d) * np.array(
        [
            [m11, m12, m13, m14],
            [m12, m22, -m14, m24],
            [m13, -m14, m11, -m12],
            [m14, m24, -m12, m22],
        ]
    )
    r12 = (1 / 10 - phi / 2) * L
    r22 = (2 / 15 + phi / 6 + p2 / 3) * L * L
    r24 = (-1 / 30 - phi / 6 + p2 / 6) * L * L
    mr = rho_i_kg_m / (d * d * L) * np.array(
        [
            [6 / 5, r12, -6 / 5, r12],
            [r12, r22, -r12, r24],
            [-6 / 5, -r12, 6 / 5, -r12],
            [r12, r24, -r12, r22],
        ]
    )
    return k, mt + mr


def timoshenko_beam(
    length_m: float,
    youngs_modulus_pa: float,
    shear_modulus_pa: float,
    density_kg_m3: float,
    area_m2: float,
    i_y_m4: float,
    i_z_m4: float,
    torsion_constant_m4: float,
    shear_coeff_y: float,
    shear_coeff_z: float,
    shear_centre_z_m: float = 0.0,
) -> tuple[Array, Array]:
    """Local 12x12 stiffness and mass of a straight 3D Timoshenko beam.

    ``i_y_m4`` is the second moment about the local y axis (bending in the x-z plane,
    shear along z, coefficient ``shear_coeff_z``); ``i_z_m4`` about z (x-y plane, shear
    along y). ``shear_centre_z_m`` is the shear centre's height above the centroid.
    """
    E, G, rho, A, L = youngs_modulus_pa, shear_modulus_pa, density_kg_m3, area_m2, length_m
    K = np.zeros((12, 12))
    M = np.zeros((12, 12))
    # axial
    ax = [0, 6]
    K[np.ix_(ax, ax)] += E * A / L * np.array([[1.0, -1.0], [-1.0, 1.0]])
    M[np.ix_(ax, ax)] += rho * A * L / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    # torsion about the shear centre (stiffness) and the centroid (inertia)
    tx = [3, 9]
    K[np.ix_(tx, tx)] += G * torsion_constant_m4 / L * np.array([[1.0, -1.0], [-1.0, 1.0]])
    M[np.ix_(tx, tx)] += rho * (i_y_m4 + i_z_m4) * L / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    # bending in x-y: v and theta_z = dv/dx
    kb, mb = plane_bending(L, E * i_z_m4, shear_coeff_y * G * A, rho * A, rho * i_z_m4)
    xy = [1, 5, 7, 11]
    # bending in x-z: w and theta_y = -dw/dx, so the slope DOF enters with a minus sign
    kc, mc = plane_bending(L, E * i_y_m4, shear_coeff_z * G * A, rho * A, rho * i_y_m4)
    xz = [2, 4, 8, 10]
    sign = np.diag([1.0, -1.0, 1.0, -1.0])
    kc, mc = sign @ kc @ sign, sign @ mc @ sign
    M[np.ix_(xy, xy)] += mb
    M[np.ix_(xz, xz)] += mc
    Ks = np.zeros((12, 12))
    Ks[np.ix_(xy, xy)] += kb
    Ks[np.ix_(xz, xz)] += kc
    # lateral shear-centre displacement v_s = v - e_z * theta_x (rotation theta_x moves a
    # point at height e_z by -e_z * theta_x along y)
    T = np.eye(12)
    T[1, 3] = T[7, 9] = -shear_centre_z_m
    K += T.T @ Ks @ T
    return K, M


def rectangle_torsion_constant(a_m: float, b_m: float) -> float:
    """Saint-Venant torsion constant of a solid a x b rectangle (Roark's series fit)."""
    a, b = max(a_m, b_m), min(a_m, b_m)
    r = b / a
    return a * b**3 * (1.0 / 3.0 - 0.21 * r * (1.0 - r**4 / 12.0))


def rectangle_shear_coefficient(nu: float) -> float:
    """Cowper's (1966) Timoshenko shear coefficient of a solid rectangle."""
    return 10.0 * (1.0 + nu) / (12.0 + 11.0 * nu)


@dataclass(frozen=True)
class BarSection:
    """Section properties of a straight bar: area (m^2), second moments about the
    horizontal and the vertical axis (m^4), Saint-Venant torsion constant (m^4) and the
    Timoshenko shear coefficients for vertical and horizontal shear."""

    area_m2: float
    i_vertical_m4: float
    i_horizontal_m4: float
    torsion_m4: float
    kappa_vertical: float
    kappa_horizontal: float


def bar_section(width_m: float, height_m: float, wall_m: float, nu: float) -> BarSection:
    """A solid rectangle (``wall_m`` = 0) or a closed rectangular tube of wall ``wall_m``.

    The tube decouples a bar's mass from its bending stiffness and its vertical from its
    horizontal bending: a steel sleeper made from a hollow section has the mass of a thin
    bar and the bending stiffness of a thick one. Tube torsion by Bredt (thin-walled, at
    the wall's mid-line); its shear coefficients are the walls parallel to the shear
    (Cowper's thin-walled box: the webs carry it) over the whole area.
    """
    b, h, t = width_m, height_m, wall_m
    if t <= 0.0:
        return BarSection(b * h, b * h**3 / 12.0, h * b**3 / 12.0, rectangle_torsion_constant(b, h),
                          rectangle_shear_coefficient(nu), rectangle_shear_coefficient(nu))
    bi, hi = b - 2.0 * t, h - 2.0 * t
    area = b * h - bi * hi
    bm, hm = b - t, h - t
    return BarSection(
        area, (b * h**3 - bi * hi**3) / 12.0, (h * b**3 - hi * bi**3) / 12.0,
        2.0 * t * bm**2 * hm**2 / (bm + hm),
        min(2.0 * t * h / area, rectangle_shear_coefficient(nu)),
        min(2.0 * t * b / area, rectangle_shear_coefficient(nu)),
    )


def rigid_offset(offset_m: Array) -> Array:
    """3x6 map from a node's (u, theta) to the displacement of a point at ``offset_m``.

    Small rotations: u_point = u + theta x r.
    """
    rx, ry, rz = offset_m
    skew = np.array([[0.0, rz, -ry], [-rz, 0.0, rx], [ry, -rx, 0.0]])  # theta x r = -r x theta
    return np.hstack([np.eye(3), skew])


def offset_link(offset_a_m: Array, offset_b_m: Array) -> Array:
    """6x12 map from two nodes' DOFs to the relative motion (point a minus point b).

    Rows: three relative translations of the two attachment points, three relative
    rotations. Both nodes' DOFs must be expressed in the same frame.
    """
    B = np.zeros((6, 12))
    B[:3, :6] = rigid_offset(np.asarray(offset_a_m, float))
    B[:3, 6:] = -rigid_offset(np.asarray(offset_b_m, float))
    B[3:, 3:6] = np.eye(3)
    B[3:, 9:12] = -np.eye(3)
    return B
