"""Linear model of one wheel assembly, in the frame of the main beam.

Coordinates (metres; the frame moves with the main beam at the rolling speed, so its
x is the rolling direction; y lateral towards the ring centre; z up):

==========  =====================================================================
0, 1, 2     axle box with guiding block: x, y, z
3, 4, 5     wheel (rigid, with its stub axle): x, y, z of the wheel centre
6           extra rotation of the wheel as tread arc, s = r * (phi - Omega0 t)
7 ...       flexible wheel modes, modal coordinate = displacement at the contact
==========  =====================================================================

The contact point of the wheel moves by ``W.T @ q``: x by x_w - s (a faster-turning
wheel moves its tread backwards at the contact), y and z by the wheel centre, and
every coordinate by the flexible modes along their directions. The contact force on
the wheel enters as ``W @ F``. The axle box hangs on the primary suspension (z) and the
guiding shafts (x, y) from the main beam; the preload acts on it from the beam.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver_bridge.rolling_parameters import WheelAssembly

N_RIGID = 7


@dataclass(frozen=True)
class WheelAssemblyModel:
    """Mass, damping, stiffness (n x n), contact map ``W`` (n x 3) and output maps."""

    M: NDArray[np.float64]
    C: NDArray[np.float64]
    K: NDArray[np.float64]
    W: NDArray[np.float64]
    radius_m: float
    axle_box_dofs: tuple[int, int, int] = (0, 1, 2)

    @property
    def n(self) -> int:
        return int(self.M.shape[0])

    def wheel_point_map(self) -> NDArray[np.float64]:
        """(n, 3): the wheel's acceleration sensor point, on the tread next to the
        contact (rigid motion plus the flexible modes, without the tread's rotation)."""
        S = self.W.copy()
        S[6, 0] = 0.0
        return S

    def axle_box_map(self) -> NDArray[np.float64]:
        S = np.zeros((self.n, 3))
        for i, d in enumerate(self.axle_box_dofs):
            S[d, i] = 1.0
        return S


def wheel_assembly_model(p: WheelAssembly) -> WheelAssemblyModel:
    nm = len(p.flexible_modes)
    n = N_RIGID + nm
    r = p.wheel_radius_m
    M = np.zeros((n, n))
    K = np.zeros((n, n))
    C = np.zeros((n, n))
    W = np.zeros((n, 3))
    mw, mab = p.wheel_mass_kg, p.axle_box_mass_kg
    for d in range(3):
        M[d, d] = mab
        M[3 + d, 3 + d] = mw
    M[6, 6] = p.wheel_spin_inertia_kg_m2 / r**2

    def spring(i: int, j: int | None, k: float, c: float) -> None:
        K[i, i] += k
        C[i, i] += c
        if j is not None:
            K[j, j] += k
            C[j, j] += c
            K[i, j] -= k
            K[j, i] -= k
            C[i, j] -= c
            C[j, i] -= c

    # main beam -> axle box: guiding shafts in x, y; primary suspension in z
    spring(0, None, p.guide_stiffness_n_per_m, p.guide_damping_ns_per_m)
    spring(1, None, p.guide_stiffness_n_per_m, p.guide_damping_ns_per_m)
    spring(2, None, p.suspension_stiffness_n_per_m, p.suspension_damping_ns_per_m)
    # axle: bending in x and z sets the published axle-bending mode with the box clamped
    for d, f_hz in ((0, p.axle_bending_hz), (1, p.axle_lateral_hz), (2, p.axle_bending_hz)):
        k = mw * (2 * math.pi * f_hz) ** 2
        c = 2.0 * p.axle_bending_damping_ratio * math.sqrt(k * mw)
        spring(d, 3 + d, k, c)
    W[3, 0] = 1.0
    W[6, 0] = -1.0
    W[4, 1] = 1.0
    W[5, 2] = 1.0
    for j, mode in enumerate(p.flexible_modes):
        i = N_RIGID + j
        w = 2 * math.pi * mode.frequency_hz
        M[i, i] = mode.modal_mass_kg
        K[i, i] = mode.modal_mass_kg * w * w
        C[i, i] = 2.0 * mode.damping_ratio * mode.modal_mass_kg * w
        e = np.array([mode.direction_x, mode.direction_y, mode.direction_z])
        W[i] = e / np.linalg.norm(e)
    return WheelAssemblyModel(M, C, K, W, r)
