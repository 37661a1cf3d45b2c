"""Linear model of one wheel assembly, in the frame of the main beam.

Coordinates (metres; the frame moves with the main beam at the rolling speed, so its
x is the rolling direction; y lateral towards the ring centre; z up):

==========  =====================================================================
0, 1, 2     axle box with guiding block: x, y, z
3, 4, 5     wheel hub (the wheel's rigid motion, with its stub axle): x, y, z
6           extra rotation of the wheel as tread arc, s = r * (phi - Omega0 t)
7 ...       flexible wheel modes: deflection at the contact relative to the hub
==========  =====================================================================

The contact point of the wheel moves by ``W.T @ q``: x by x_w - s (a faster-turning
wheel moves its tread backwards at the contact), y and z by the hub, and every
coordinate by the flexible modes along their directions. The contact force on the
wheel enters as ``W @ F``. The axle box hangs on the primary suspension (z) and the
guiding shafts (x, y) from the main beam; the preload acts on it from the beam.

Each flexible mode is a rim mass ``m_j`` riding on the hub: its absolute motion is the
hub's plus its deflection ``eta_j`` along its direction ``e_j``, so the kinetic energy
couples the two (``M[hub, j] = g_j m_j e_j``, ``g_j`` the mode's ``hub_coupling``: 1
where the hub moves in the mode, 0 for a self-equilibrated one) and the mode's elastic
reaction acts on the hub - it passes through the axle, i.e. through the dynamometer,
into the box. The hub
carries the whole wheel mass (the modal masses are shares of it), so Newton on the wheel
reads ``F_contact - F_dynamometer = m_wheel * a_cm`` with ``a_cm`` the wheel's centre of
mass (:meth:`WheelAssemblyModel.centre_of_mass_map`): the dynamometer reading follows
from the contact force and that one acceleration, with one mass, the wheel model's.

Frequencies are read as the assembly's own (box on its suspension and guides, no rail)
in the calibrated rig - the axle springs and the mode springs are tuned so that the
assembly's undamped eigenfrequencies are the published ones (:func:`tuned_springs`) -
or one oscillator at a time against a clamped box or hub (``frequencies_of_assembly``
false, the published rig's reading: :func:`clamped_springs`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import eigh
from scipy.optimize import brentq, least_squares

from solver_bridge.rolling_parameters import WheelAssembly
from solver_bridge.schema import ParameterError

N_RIGID = 7
HUB = (3, 4, 5)


@dataclass(frozen=True)
class WheelAssemblyModel:
    """Mass, damping, stiffness (n x n), contact map ``W`` (n x 3) and output maps."""

    M: NDArray[np.float64]
    C: NDArray[np.float64]
    K: NDArray[np.float64]
    W: NDArray[np.float64]
    radius_m: float
    wheel_mass_kg: float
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

    def centre_of_mass_map(self) -> NDArray[np.float64]:
        """(n, 3): the wheel's centre of mass - the hub plus each mode's rim mass share
        of its deflection (``m_j / m_wheel * e_j``)."""
        S = np.zeros((self.n, 3))
        for i, d in enumerate(HUB):
            S[d, i] = 1.0
        for i in range(N_RIGID, self.n):
            S[i] = self.M[HUB, i] / self.wheel_mass_kg
        return S

    def free_modes(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Undamped eigenfrequencies (Hz, ascending) and mass-normalised shapes of the
        assembly on its suspension and guides, free of the rail."""
        lam, vec = eigh(self.K, self.M)
        return np.sqrt(np.clip(lam, 0.0, None)) / (2 * math.pi), vec


def _assemble(p: WheelAssembly, k_axle: NDArray[np.float64], k_mode: NDArray[np.float64]):
    nm = len(p.flexible_modes)
    n = N_RIGID + nm
    r = p.wheel_radius_m
    M = np.zeros((n, n))
    K = np.zeros((n, n))
    C = np.zeros((n, n))
    W = np.zeros((n, 3))
    mw, mb = p.wheel_mass_kg, p.box_mass_kg
    for d in range(3):
        M[d, d] = mb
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
    # axle: the wheel hub on the box, x and z bending, y lateral; damping as a ratio of
    # the wheel-on-box oscillator (reduced mass)
    mu = axle_damping_mass_kg(p)
    for d in range(3):
        c = 2.0 * p.axle_bending_damping_ratio * math.sqrt(k_axle[d] * mu)
        spring(d, 3 + d, float(k_axle[d]), c)
    W[3, 0] = 1.0
    W[6, 0] = -1.0
    W[4, 1] = 1.0
    W[5, 2] = 1.0
    for j, mode in enumerate(p.flexible_modes):
        i = N_RIGID + j
        e = np.array([mode.direction_x, mode.direction_y, mode.direction_z])
        e = e / np.linalg.norm(e)
        m = mode.modal_mass_kg
        M[i, i] = m
        M[3:6, i] = M[i, 3:6] = mode.hub_coupling * m * e  # the rim mass rides on the hub
        K[i, i] = k_mode[j]
        C[i, i] = 2.0 * mode.damping_ratio * m * 2 * math.pi * mode.frequency_hz
        W[i] = e
    return M, C, K, W


def _targets(p: WheelAssembly) -> NDArray[np.float64]:
    return np.array([p.axle_bending_hz, p.axle_lateral_hz, p.axle_bending_hz]
                    + [m.frequency_hz for m in p.flexible_modes])


def tuned_springs(p: WheelAssembly) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Axle stiffnesses (x, y, z) and mode stiffnesses (N/m) that put the assembly's
    eigenfrequencies at the given ones.

    The assembly has as many modes above its box-on-guides modes as there are tuned
    springs; those, sorted, are fitted to the sorted targets by least squares in log
    stiffness, from the uncoupled estimate (each oscillator alone: the reduced mass of
    wheel and box on the axle, each rim mass on a free hub), which keeps every spring
    on its own mode's branch. Modes marked ``tuned_alone`` are added afterwards, one at
    a time, each by its own spring only (:func:`_tune_added`): refitting everything
    with them in the sorted match let an added mode take over another oscillator's
    target as it passed it (the axle's bending spring re-tuned to a wheelset mode at
    1.27-1.54 kHz, the axle's lateral mode pushed to 2.2 kHz, and at 1.6 kHz the
    branches swapped back), so its effect on the twin jumped with its frequency.
    """
    alone = [j for j, m in enumerate(p.flexible_modes) if m.tuned_alone]
    if alone:
        rig_idx = [j for j in range(len(p.flexible_modes)) if j not in alone]
        rig = dataclasses.replace(p, flexible_modes=tuple(p.flexible_modes[j] for j in rig_idx))
        k_axle, k_rig = tuned_springs(rig)
        k_mode = np.zeros(len(p.flexible_modes))
        k_mode[rig_idx] = k_rig
        done = list(rig_idx)
        for j in alone:
            done.append(j)
            sub = dataclasses.replace(p, flexible_modes=tuple(p.flexible_modes[i] for i in done))
            k_mode[j] = _tune_added(sub, k_axle, k_mode[done[:-1]])
        return k_axle, k_mode
    mw, mb = p.wheel_mass_kg, p.box_mass_kg
    mu = mw * mb / (mw + mb)
    tgt = _targets(p)
    w2 = (2 * math.pi * tgt) ** 2
    k0 = np.concatenate([mu * w2[:3], [m.modal_mass_kg * (1.0 - m.hub_coupling**2 * m.modal_mass_kg / mw) for m in p.flexible_modes] * w2[3:]])
    nt = tgt.size
    idx = np.argsort(tgt)
    order = tgt[idx]
    # the axle's lateral frequency is an estimate, the rest published: where the lateral
    # axle mode and a hub-riding wheel mode veer apart (both move the hub laterally),
    # the published one is kept and the estimate gives way
    weight = np.where(idx == 1, 0.05, 1.0)

    def resid(logk: NDArray[np.float64]) -> NDArray[np.float64]:
        k = np.exp(logk)
        M, _c, K, _w = _assemble(p, k[:3], k[3:])
        lam = eigh(K, M, eigvals_only=True)
        f = np.sqrt(np.clip(lam, 0.0, None)) / (2 * math.pi)
        return weight * np.log(f[-nt:] / order)

    sol = least_squares(resid, np.log(k0), xtol=1e-12, ftol=1e-12, gtol=1e-12)
    k = np.exp(sol.x)
    return k[:3], k[3:]


def _tune_added(p: WheelAssembly, k_axle: NDArray[np.float64], k_rest: NDArray[np.float64]) -> float:
    """The stiffness (N/m) of the last of ``p``'s modes that puts an eigenfrequency of the
    assembly at that mode's frequency, every other spring held.

    With the spring at zero the added rim mass is a zero-frequency mode below all the
    others; infinitely stiff, it rides on the hub, whose mass already holds it - the
    assembly without the mode. Every eigenvalue rises with the stiffness (Rayleigh), so
    the one that starts below the target and ends above it, the (n + 1)-th with n the
    assembly's eigenfrequencies below the target, crosses it once: a unique root,
    continuous in the target (near another mode the two share the motion, as they do).
    """
    target = p.flexible_modes[-1].frequency_hz
    base = dataclasses.replace(p, flexible_modes=p.flexible_modes[:-1])
    M0, _c, K0, _w = _assemble(base, k_axle, k_rest)
    n_below = int(np.sum(np.sqrt(np.clip(eigh(K0, M0, eigvals_only=True), 0.0, None)) / (2 * math.pi) < target))

    def gap(logk: float) -> float:
        M, _c, K, _w = _assemble(p, k_axle, np.append(k_rest, math.exp(logk)))
        f = np.sqrt(np.clip(eigh(K, M, eigvals_only=True), 0.0, None)) / (2 * math.pi)
        return math.log(max(f[n_below], 1e-300) / target)

    m = p.flexible_modes[-1]
    k0 = math.log(m.modal_mass_kg * (2 * math.pi * target) ** 2)
    lo, hi = k0, k0
    # a target on one of the others' frequencies is reached only in a limit (the spring at
    # zero or rigid): within 8 decades the branch is then there to the last digits
    span = 8 * math.log(10.0)
    g_lo = gap(lo)
    while g_lo >= 0.0 and lo > k0 - span:
        lo -= math.log(10.0)
        g_lo = gap(lo)
    g_hi = gap(hi)
    while g_hi <= 0.0 and hi < k0 + span:
        hi += math.log(10.0)
        g_hi = gap(hi)
    if g_lo >= 0.0 or g_hi <= 0.0:
        if min(abs(g_lo), abs(g_hi)) < 1e-6:
            return math.exp(lo if abs(g_lo) < abs(g_hi) else hi)
        # the added mode shares its direction with another one nearby: their coupling
        # leaves a band no stiffness of its own spring reaches
        raise ParameterError("wheel.flexible_modes",
                             f"the mode at {target:g} Hz (tuned alone): with the other springs as tuned the assembly "
                             "has no mode there - its coupling with a mode nearby leaves that band free")
    return math.exp(brentq(gap, lo, hi, xtol=1e-13, rtol=1e-13))


def clamped_springs(p: WheelAssembly) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Axle and mode stiffnesses (N/m) for frequencies read one oscillator at a time: the
    wheel on its axle against a clamped box, each rim mass on a clamped hub."""
    w2 = (2 * math.pi * _targets(p)) ** 2
    return p.wheel_mass_kg * w2[:3], np.array([m.modal_mass_kg for m in p.flexible_modes]) * w2[3:]


def axle_springs(p: WheelAssembly) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The assembly's axle and mode stiffnesses (N/m), as ``frequencies_of_assembly`` reads
    the frequencies."""
    return tuned_springs(p) if p.frequencies_of_assembly else clamped_springs(p)


def axle_damping_mass_kg(p: WheelAssembly) -> float:
    """The mass the axle's damping ratio refers to: the wheel-on-box oscillator's reduced
    mass for assembly frequencies, the wheel alone against a clamped box otherwise."""
    mw, mb = p.wheel_mass_kg, p.box_mass_kg
    return mw * mb / (mw + mb) if p.frequencies_of_assembly else mw


def wheel_assembly_model(p: WheelAssembly) -> WheelAssemblyModel:
    k_axle, k_mode = axle_springs(p)
    M, C, K, W = _assemble(p, k_axle, k_mode)
    return WheelAssemblyModel(M, C, K, W, p.wheel_radius_m, p.wheel_mass_kg)
