"""The wheel assembly's dynamometer and the optional inertia-compensation filter.

What the rig's dynamometer measures: the force in the load path between the wheel
(with its stub axle) and the axle box, i.e. the contact force minus the inertia force
of the mass between contact and sensor,

    F_dyn = F_contact - m_below * a_wheel      (per axis, m_below = wheel and stub axle)

so it follows the contact force at low frequency, reads a little low at P2 (where the
whole unsprung mass moves together), peaks at the wheel-on-box resonance (the wheel on
its axle against the free axle box, ~1.4 kHz in x and z) and falls away above it, where
the wheel moves much more than the box it is measured against. The mass below the
sensor and the axle it rides on come from the twin's wheel-assembly model
(:func:`axle_model`), never from a second copy.

Inertia compensation, as a rig could build it, from *measured* signals only: the
dynamometer force itself and the axle-box accelerometers. The axle (stiffness k and
damping c per axis, known to the rig team from a modal test of the wheel assembly:
k = m (2 pi f_axle)^2, c = 2 zeta sqrt(k m)) carries F_dyn, so the wheel's motion
relative to the box is F_dyn / (k + c s):

    a_wheel ~ a_box + R(s) F_dyn,   R(s) = s^2 / (k + c s)
    F_comp  = F_dyn + m * a_wheel

Discrete design, in the DAQ's sample domain (no bilinear map, so no frequency warping):
R is a finite impulse response r = d2 * u, the exact second difference d2 (so a
static or ramping force gives no correction at all) times a short FIR u fitted by
weighted least squares to R(w) exp(-j w D T) / d2(w) over the band, with the fit
weighted towards the axle resonances, where the compensated force is a small
difference of large terms. The reading and the box term go through the same delay
D, and all of it through one band limit l, a linear-phase low-pass FIR flat (0.05 dB)
to ``comp_band_hz`` with unit gain at 0 Hz; for a rigid wheel

    F_comp[n] = l * ( F_dyn[n - D] + m a_box[n - D] + m (r * F_dyn)[n] )

so inside the band the compensated force is the true one delayed, in magnitude and
phase, and above it the correction's growing gain on the DAQ's noise floor is cut.

A wheel whose flexible modes ride on the hub (the default wheel's 1-nodal-circle,
0-diameter mode at 8127 Hz) puts their reaction through the axle too: a rigid-wheel
filter then misses the rim's own inertia (7-11 dB vertically at 5-8 kHz on the default
rig). The filter models them as the wheel model does - rim masses m_j on springs
k_j + c_j s riding on the hub along e_j - and eliminates the contact force from their
equations:

    a_hub = a_box + R(s) F_dyn                      (the first stage, per axis)
    A(s) eta = E^T F_dyn + (m E^T - B^T) a_hub      (:func:`hub_mode_matrix`)
    F_comp = F_dyn + m a_hub + s^2 B eta            (B[:, j] = g_j m_j e_j)

s^2 A^-1 is an n_modes x n_modes FIR matrix fitted like r (:func:`hub_mode_firs`).
Where two modes' reactions on the hub cancel (A singular: 4.1 kHz, a direction in the
y-z plane, on a wheel whose 1-diameter mode also reacted on the hub) the contact force
does not reach the axle at all; the inverse is regularised there
(:func:`hub_mode_inverse`) and that direction given up. The band limit is applied once
per axis to the sum (folded: it is symmetric); the whole path's delay is the same at
every frequency, D + D_modes plus half the band limit's length
(:attr:`InertiaCompensation.delay_samples`; :meth:`InertiaCompensation.delay_s`
measures it from the path's phase: 0.98 ms at 25.6 kHz, 0.33 ms at 51.2 kHz).

Where nothing can do better (and the twin shows it, BENCHMARKS.md):

- Noise: above the axle mode the wheel's acceleration shows only as the force it puts
  through the stiff axle, (w / w_axle)^2 smaller, so the dynamometer's noise floor is
  amplified by that factor (the compensated floor over the raw one: about +25 dB in the
  5 kHz 1/3-octave band, +29 to +33 dB at 8 kHz; +14 dB below 2 kHz from the
  axle-box accelerometers' floor times the mass): physics, not the filter.
- At the wheel-on-box resonance the contact force is a few per cent of F_dyn (the
  rest is the wheel's inertia): the compensated level there is set by the axle's
  damping and frequency as the modal test gave them, which no signal measured in
  running carries (the box's accelerometers add nothing the dynamometer force does not
  already fix). A filter 2 % off in frequency is up to 2.0 dB off in that band, one
  with twice the damping 1.6 dB.
- Along the direction in which the hub-riding modes' reactions cancel, the contact
  force leaves no trace in the axle: given up, not guessed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sensors.iir import modal_compensation
from solver_bridge.rolling_parameters import WheelAssembly
from solver_bridge.schema import ParameterError, param

AXES = "xyz"


@dataclass(frozen=True)
class HubMode:
    """A flexible wheel mode whose rim mass rides on the hub, as the filter knows it: the
    rim mass, its frequency on a clamped hub (sqrt(k / m) / 2 pi, not the free wheel's),
    its damping ratio there, its unit direction at the contact (x, y, z) and the share
    of the rim mass riding on the hub (``WheelMode.hub_coupling``)."""

    mass_kg: float
    frequency_hz: float
    damping_ratio: float
    direction: tuple[float, float, float]
    hub_coupling: float

    @property
    def stiffness_n_per_m(self) -> float:
        return self.mass_kg * (2 * math.pi * self.frequency_hz) ** 2

    @property
    def damping_ns_per_m(self) -> float:
        return 2.0 * self.damping_ratio * self.mass_kg * 2 * math.pi * self.frequency_hz


@dataclass(frozen=True)
class AxleModel:
    """The wheel assembly as the dynamometer sees it: the mass between the contact and
    the sensor, the axle carrying it (per axis x, y, z: the wheel's frequency on the
    axle with the box clamped, Hz; one damping ratio) and the flexible modes whose
    reaction the hub carries through the axle (none for a rigid wheel)."""

    mass_below_kg: float
    axle_hz: tuple[float, float, float]
    damping_ratio: float
    modes: tuple[HubMode, ...] = ()

    def stiffness_n_per_m(self, axis: int) -> float:
        return self.mass_below_kg * (2 * math.pi * self.axle_hz[axis]) ** 2

    def damping_ns_per_m(self, axis: int) -> float:
        return 2.0 * self.damping_ratio * math.sqrt(self.stiffness_n_per_m(axis) * self.mass_below_kg)


def axle_model(wheel: WheelAssembly) -> AxleModel:
    """The dynamometer's view of the twin's wheel-assembly model: its wheel mass, its
    axle springs and dampers and its hub-riding modes' springs and dampers as the solver
    builds them (``solver_bridge.wheel_assembly`` tunes them so that the whole
    assembly's modes sit at the published frequencies), as box- or hub-clamped
    frequencies and damping ratios - one source for every mass and spring."""
    from solver_bridge.wheel_assembly import axle_damping_mass_kg, axle_springs

    m = wheel.wheel_mass_kg
    k_axle, k_mode = axle_springs(wheel)
    hz = tuple(float(math.sqrt(k / m) / (2 * math.pi)) for k in k_axle)
    # the solver's damping ratio may refer to the wheel-on-box reduced mass
    zeta = wheel.axle_bending_damping_ratio * math.sqrt(axle_damping_mass_kg(wheel) / m)
    modes = []
    for mode, k in zip(wheel.flexible_modes, k_mode):
        if mode.hub_coupling <= 0.0:
            continue  # self-equilibrated: the axle carries nothing of it
        f_k = math.sqrt(k / mode.modal_mass_kg) / (2 * math.pi)
        d = np.array([mode.direction_x, mode.direction_y, mode.direction_z])
        d = d / np.linalg.norm(d)
        # the solver's damper is 2 zeta m (2 pi f) at the mode's assembly frequency f
        modes.append(HubMode(mode.modal_mass_kg, f_k, mode.damping_ratio * mode.frequency_hz / f_k,
                             (float(d[0]), float(d[1]), float(d[2])), mode.hub_coupling))
    return AxleModel(m, (hz[0], hz[1], hz[2]), zeta, tuple(modes))


@dataclass(frozen=True)
class DynamometerParameters:
    """The compensation switch and the rig team's own estimates for its filter.

    The estimates are what a modal test of the rig's wheel assembly gave; left out
    (None), the filter takes the twin's wheel-model value, i.e. it is designed at the
    twin's exact axle - the design point, which a rig never has. Set them to judge the
    method off its design point (BENCHMARKS.md: axle frequency +-2 %, damping 0.01
    and 0.04)."""

    compensation: bool = False
    comp_mass_kg: float | None = param(None, unit="kg", lo=0.0, lo_open=True, hi=100.0,
                                       doc="mass the compensation adds back (rig estimate; None: the wheel model's)")
    comp_axle_bending_hz: float | None = param(None, unit="Hz", lo=10.0, hi=50e3,
                                               doc="x and z, from the modal test (None: the wheel model's)")
    comp_axle_lateral_hz: float | None = param(None, unit="Hz", lo=10.0, hi=50e3, doc="y (None: the wheel model's)")
    comp_axle_damping_ratio: float | None = param(None, lo=0.0, hi=1.0, doc="(None: the wheel model's)")
    comp_band_hz: float = param(10000.0, unit="Hz", lo=100.0, hi=50e3,
                                doc="the compensated force is flat (0.05 dB) to here and cut above it")
    comp_wheel_modes: bool = param(True, doc="the filter models the wheel's hub-riding modes (false: a rigid wheel)")
    comp_wheel_mode_scale: float = param(1.0, lo=0.5, hi=2.0,
                                         doc="the modal test's hub-mode frequencies over the wheel model's")

    def filter_axle(self, axle: AxleModel) -> AxleModel:
        """The axle the filter is designed for: the rig's estimates where given."""
        hz = list(axle.axle_hz)
        if self.comp_axle_bending_hz is not None:
            hz[0] = hz[2] = self.comp_axle_bending_hz
        if self.comp_axle_lateral_hz is not None:
            hz[1] = self.comp_axle_lateral_hz
        modes = tuple(dataclasses.replace(m, frequency_hz=m.frequency_hz * self.comp_wheel_mode_scale)
                      for m in axle.modes) if self.comp_wheel_modes else ()
        return AxleModel(axle.mass_below_kg if self.comp_mass_kg is None else self.comp_mass_kg, (hz[0], hz[1], hz[2]),
                         axle.damping_ratio if self.comp_axle_damping_ratio is None else self.comp_axle_damping_ratio,
                         modes)


def measured_force(contact_force_n: NDArray[np.float64], wheel_centre_accel_m_s2: NDArray[np.float64],
                   mass_below_kg: float) -> NDArray[np.float64]:
    """The physical reading of the dynamometer (n x 3), before its DAQ chain: the force
    the axle carries from the (rigid) wheel to the box."""
    return np.asarray(contact_force_n) - mass_below_kg * np.asarray(wheel_centre_accel_m_s2)


def _second_difference_fit(fs_hz: float, target: NDArray[np.complex128], f: NDArray[np.float64], delay: int,
                           length: int, weight: NDArray[np.float64]) -> NDArray[np.float64]:
    """FIR r = d2 * u (d2 the exact second difference, so nothing at 0 Hz and on a ramp)
    with r(w) ~ target(w) exp(-j w delay / fs): u of ``length`` taps by weighted least squares."""
    w = 2 * np.pi * f
    T = 1.0 / fs_hz
    d2 = -((2 * fs_hz * np.sin(w * T / 2)) ** 2) * np.exp(-1j * w * T)
    goal = target * np.exp(-1j * w * delay * T) / d2
    E = np.exp(-1j * np.outer(w * T, np.arange(length))) * weight[:, None]
    A = np.vstack([E.real, E.imag])
    b = np.concatenate([(goal * weight).real, (goal * weight).imag])
    u = np.linalg.lstsq(A, b, rcond=None)[0]
    return np.convolve(np.array([1.0, -2.0, 1.0]) * fs_hz**2, u)


def relative_motion_fir(fs_hz: float, k_n_per_m: float, c_ns_per_m: float, band_hz: float,
                        max_taps: int = 31) -> tuple[NDArray[np.float64], int]:
    """FIR r and its delay D (samples) with r(w) ~ R(w) exp(-j w D / fs), R = s^2 / (k + c s):
    the wheel's acceleration relative to the box per newton through the axle.

    r = d2 * u, d2 the second difference (exact zeros at 0 Hz, so no static or ramp
    correction), u the shortest odd-length FIR whose weighted least-squares fit keeps
    the relative error of r under 1e-3 below 3 kHz and 1e-2 to ``band_hz``."""
    f = np.linspace(0.0, 0.5 * fs_hz, 4001)[1:]
    w = 2 * np.pi * f
    T = 1.0 / fs_hz
    R = -(w**2) / (k_n_per_m + 1j * c_ns_per_m * w)
    inband = f <= min(1.05 * band_hz, 0.5 * fs_hz)
    weight = np.where(inband, 1.0, 1e-3) * (1.0 + 30.0 * (f < 3000.0))
    best = None
    for nu in range(5, max_taps + 1, 2):
        d = (nu - 1) // 2 + 1
        r = _second_difference_fit(fs_hz, R, f, d, nu, weight)
        H = np.exp(-1j * np.outer(w * T, np.arange(r.size))) @ r
        err = np.abs(H / (R * np.exp(-1j * w * d * T)) - 1.0)
        worst = max(err[f < 3000.0].max() / 1e-3, err[f <= band_hz].max() / 1e-2)
        if best is None or worst < best[0]:
            best = (worst, r, d)
        if worst <= 1.0:
            break
    return best[1], best[2]


def band_limit_fir(fs_hz: float, band_hz: float) -> NDArray[np.float64]:
    """Linear-phase low-pass FIR at ``fs_hz`` (Parks-McClellan): flat to 0.05 dB up to
    ``band_hz``, at least 25 dB down from 1.5 ``band_hz`` (or just below the Nyquist
    frequency), unit gain at 0 Hz; the shortest odd length that does it."""
    from scipy.signal import remez  # here: scipy.signal costs seconds at import, and the CLI imports this module

    nyq = 0.5 * fs_hz
    stop = min(1.5 * band_hz, 0.97 * nyq)
    f = np.linspace(0.0, nyq, 2049)
    for n in range(11, 202, 2):
        h = remez(n, [0.0, band_hz, stop, nyq], [1.0, 0.0], weight=[20.0, 1.0], fs=fs_hz)
        h /= h.sum()
        H = np.abs(np.exp(-2j * np.pi * np.outer(f / fs_hz, np.arange(n))) @ h)
        ripple = np.abs(20 * np.log10(H[f <= band_hz])).max()
        if ripple <= 0.05 and 20 * np.log10(H[f >= stop].max()) <= -25.0:
            return h
    raise ParameterError("dynamometer.comp_band_hz", f"no band limit to {band_hz:g} Hz fits below the Nyquist frequency {nyq:g} Hz")


HUB_MODE_REGULARISATION = 0.2  # a direction whose hub reaction falls under this share of its static value is given up
HUB_MODE_FIR_S = 2.5e-3  # span of the hub-mode FIRs (64 taps at 25.6 kHz), centred on their delay


def hub_mode_matrix(modes: tuple[HubMode, ...], s: complex) -> NDArray[np.complex128]:
    """A(s) (n_modes x n_modes): the hub-riding modes' equations with the contact force
    eliminated, A(s) eta = E^T F_dyn + (m_wheel E^T - B^T) a_hub, where B[:, j] =
    g_j m_j e_j is the rim masses' riding on the hub. Diagonal: c_j s + k_j + s^2 m_j
    (1 - g_j); off it: -s^2 g_i m_i e_j . e_i (two modes' reactions on the hub that
    cancel: where A is singular the contact force does not reach the axle at all)."""
    nm = len(modes)
    A = np.zeros((nm, nm), np.complex128)
    for j, mj in enumerate(modes):
        for i, mi in enumerate(modes):
            if i == j:
                A[j, j] = mj.damping_ns_per_m * s + mj.stiffness_n_per_m + s * s * mj.mass_kg * (1.0 - mj.hub_coupling)
            else:
                A[j, i] = -s * s * mi.hub_coupling * mi.mass_kg * float(np.dot(mj.direction, mi.direction))
    return A


def hub_mode_conditioning(modes: tuple[HubMode, ...], f_hz: NDArray[np.float64]) -> NDArray[np.float64]:
    """The stiffness-scaled A's smallest singular value at each frequency (1 at 0 Hz):
    how much of the hub-riding modes' reaction reaches the axle in its weakest
    direction; under the regularisation the filter gives that direction up."""
    sc = 1.0 / np.sqrt(np.array([m.stiffness_n_per_m for m in modes]))
    return np.array([np.linalg.svd(hub_mode_matrix(modes, 2j * np.pi * fi) * np.outer(sc, sc), compute_uv=False).min()
                     for fi in np.atleast_1d(f_hz)])


def hub_mode_inverse(modes: tuple[HubMode, ...], s: complex,
                     regularisation: float = HUB_MODE_REGULARISATION) -> NDArray[np.complex128]:
    """A(s)^-1, regularised: in the stiffness-scaled A (the identity at 0 Hz) each
    singular direction keeps the filter factor sigma^4 / (sigma^4 + eps^4) - whole
    where the axle carries the modes' reaction, given up where it does not (the
    exact inverse there is a lightly damped pole, amplifying the noise floor without
    bound; one direction near 4.1 kHz on a wheel with its 1- and its 0-diameter modes
    on the hub)."""
    sc = 1.0 / np.sqrt(np.array([m.stiffness_n_per_m for m in modes]))
    At = hub_mode_matrix(modes, s) * sc[:, None] * sc[None, :]
    U, sv, Vh = np.linalg.svd(At)
    fac = sv**4 / (sv**4 + regularisation**4) if regularisation > 0 else np.ones_like(sv)
    return ((Vh.conj().T * (fac / sv)) @ U.conj().T) * sc[:, None] * sc[None, :]


def estimator_response(axle: AxleModel, f_hz: NDArray[np.float64],
                       regularisation: float = HUB_MODE_REGULARISATION) -> NDArray[np.complex128]:
    """The continuous-time estimator the filter stands for (no delay, no band limit):
    (n_f, 3, 6), contact force x, y, z per unit of [F_dyn x, y, z, a_box x, y, z].

    Newton on the wheel: F = F_dyn + m a_hub + s^2 B eta, the hub's acceleration from
    the axle, a_hub = a_box + s^2 / (k + c s) F_dyn, and the hub-riding modes' motion
    eta = A^-1 (E^T F_dyn + (m E^T - B^T) a_hub) (:func:`hub_mode_matrix`). A rigid
    wheel leaves 1 + m s^2 / (k + c s) on F_dyn and m on a_box."""
    f = np.atleast_1d(np.asarray(f_hz, dtype=np.float64))
    m = axle.mass_below_kg
    E = np.array([md.direction for md in axle.modes]).reshape(-1, 3)
    B = np.array([md.hub_coupling * md.mass_kg * np.array(md.direction) for md in axle.modes]).reshape(-1, 3)
    out = np.zeros((f.size, 3, 6), np.complex128)
    for n, fi in enumerate(f):
        s = 2j * np.pi * fi
        R = np.diag([s * s / (axle.stiffness_n_per_m(a) + axle.damping_ns_per_m(a) * s) for a in range(3)])
        hub = np.hstack([R, np.eye(3)])  # a_hub per [F_dyn, a_box]
        H = np.hstack([np.eye(3), np.zeros((3, 3))]) + m * hub
        if axle.modes:
            rhs = np.hstack([E, np.zeros_like(E)]) + (m * E - B) @ hub
            H = H + s * s * B.T @ hub_mode_inverse(axle.modes, s, regularisation) @ rhs
        out[n] = H
    return out


def hub_mode_firs(fs_hz: float, modes: tuple[HubMode, ...], band_hz: float,
                  regularisation: float = HUB_MODE_REGULARISATION,
                  tolerance: float = 2e-3) -> tuple[NDArray[np.float64], int]:
    """FIRs (n_modes, n_modes, taps) and their delay D (samples) for the modes'
    accelerations s^2 eta = s^2 A^-1 rhs (:func:`hub_mode_inverse`): each entry a second
    difference times a least-squares FIR, centred on its delay (the inverse is partly
    anti-causal: A has a zero in the right half-plane wherever two modes' reactions on
    the hub can cancel); the shortest length (in steps of 8 taps, at most
    ``HUB_MODE_FIR_S``) whose every entry is within ``tolerance`` of its largest value
    in band where the filter keeps the inverse. One mode on the hub needs few taps
    (s^2 / (k + c s) is smooth); two that can cancel need the whole span. Inside the
    band the filter gives up (the scaled A's smallest singular value under twice the
    regularisation) the fit weighs 1 %: the regularised target there is steep, and
    whatever a short FIR does with it would otherwise leak into the bands around."""
    nm = len(modes)
    longest = max(8, int(round(HUB_MODE_FIR_S * fs_hz)))
    f = np.linspace(0.0, 0.5 * fs_hz, 3001)[1:]
    target = np.array([(2j * np.pi * fi) ** 2 * hub_mode_inverse(modes, 2j * np.pi * fi, regularisation) for fi in f])
    smin = hub_mode_conditioning(modes, f)
    inband = f <= min(1.05 * band_hz, 0.5 * fs_hz)
    weight = np.where(inband, 1.0, 1e-3) * np.where(smin < 2.0 * regularisation, 0.01, 1.0)
    kept = (f <= band_hz) & (smin >= 3.0 * regularisation)
    w = 2 * np.pi * f[kept] / fs_hz
    best = None
    for length in list(range(8, longest, 8)) + [longest]:
        delay = length // 2
        taps = np.zeros((nm, nm, length + 2))
        worst = 0.0
        for k in range(nm):
            for j in range(nm):
                taps[k, j] = _second_difference_fit(fs_hz, target[:, k, j], f, delay, length, weight)
                got = np.exp(-1j * np.outer(w, np.arange(length + 2))) @ taps[k, j]
                want = target[kept, k, j] * np.exp(-1j * w * delay)
                worst = max(worst, float(np.abs(got - want).max() / max(np.abs(want).max(), 1e-300)))
        if best is None or worst < best[0]:
            best = (worst, taps, delay)
        if worst <= tolerance:
            break
    return best[1], best[2]


class InertiaCompensation:
    """Streaming compensation filter at sample rate ``fs_hz``: three axes per wheel,
    ``n_wheels`` wheels side by side (columns x, y, z of wheel 1, then wheel 2, ...).
    ``axle``: the twin's wheel as the dynamometer sees it, of which ``p`` may override
    the rig team's estimates (:meth:`DynamometerParameters.filter_axle`).

    Stages (module docstring): the hub's acceleration from the box's and the axle's
    relative motion, r = d2 * u per axis (delay D1); for a wheel with hub-riding modes,
    their accelerations from the axle force and the hub (an n_modes x n_modes FIR
    matrix, delay D2) and their reaction; all through one band limit."""

    def __init__(self, fs_hz: float, p: DynamometerParameters, axle: AxleModel, n_wheels: int = 1) -> None:
        if not 1 <= n_wheels <= 2:
            raise ValueError(f"n_wheels must be 1 or 2, got {n_wheels}")
        if p.comp_band_hz >= 0.95 * 0.5 * fs_hz:
            raise ParameterError("dynamometer.comp_band_hz",
                                 f"{p.comp_band_hz:g} Hz must be below 95 % of the DAQ's Nyquist frequency {0.5 * fs_hz:g} Hz")
        self.fs = fs_hz
        self.n_wheels = n_wheels
        self.p = p
        self.axle = p.filter_axle(axle)
        m = self.axle.mass_below_kg
        if m <= 0.0:
            raise ParameterError("dynamometer.comp_mass_kg", "the compensation needs a mass below the sensor above 0 kg")
        self.mass = m
        firs, delays = [], []
        for ax in range(3):
            r, d = relative_motion_fir(fs_hz, self.axle.stiffness_n_per_m(ax), self.axle.damping_ns_per_m(ax), p.comp_band_hz)
            firs.append(r)
            delays.append(d)
        # one delay for all axes (the longest; the shorter FIRs padded in front)
        d_r = max(delays)
        n_r = max(r.size + d_r - d for r, d in zip(firs, delays))
        self.taps_r = np.zeros((3, n_r))
        for ax, (r, d) in enumerate(zip(firs, delays)):
            self.taps_r[ax, d_r - d:d_r - d + r.size] = r
        self.delay_r = d_r
        modes = self.axle.modes
        nm = len(modes)
        self.e = np.array([md.direction for md in modes]).reshape(nm, 3)
        self.rhs_box = np.array([m - md.hub_coupling * md.mass_kg for md in modes])
        self.reaction = np.array([md.hub_coupling * md.mass_kg * np.array(md.direction) for md in modes]).reshape(nm, 3)
        if nm:
            self.taps_m, self.delay_m = hub_mode_firs(fs_hz, modes, p.comp_band_hz)
        else:
            self.taps_m, self.delay_m = np.zeros((0, 0, 1)), 0
        self.band = band_limit_fir(fs_hz, p.comp_band_hz)
        # exact: r and the mode FIRs fit their targets times exp(-j w D), l is linear-phase
        self.delay_samples = d_r + self.delay_m + (self.band.size - 1) // 2
        lf = max(n_r - 1, d_r + self.delay_m)
        self._hist = [(np.zeros((3, lf)), np.zeros((3, d_r)), np.zeros((3, self.delay_m)),
                       np.zeros((nm, self.taps_m.shape[2] - 1)), np.zeros((3, self.band.size - 1)))
                      for _ in range(n_wheels)]
        # which axes a compensated axis reads: its own, and those its wheel's hub modes couple it to
        self.reads = (np.abs(self.reaction.T) @ np.abs(self.e) > 0) | np.eye(3, dtype=bool)
        self.hist_clip = np.zeros((3 * n_wheels, lf + self.taps_m.shape[2] + self.band.size), np.bool_)
        self.started = False

    # --- the filter's response ----------------------------------------------------------
    def response(self, f_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
        """The whole discrete path at ``f_hz``: (n_f, 3, 6), compensated force x, y, z
        per unit of [F_dyn x, y, z, a_box x, y, z] (each input a sampled sinusoid)."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=np.float64))
        out = np.zeros((f.size, 3, 6), np.complex128)
        nm = self.e.shape[0]
        for n, fi in enumerate(f):
            z = np.exp(-2j * np.pi * fi / self.fs)
            R = np.array([np.polyval(self.taps_r[a][::-1], z) for a in range(3)])
            hub = np.hstack([np.diag(R), np.eye(3) * z**self.delay_r])
            fd = np.hstack([np.eye(3), np.zeros((3, 3))]) * z**self.delay_r
            H = fd * z**self.delay_m + self.mass * hub * z**self.delay_m
            if nm:
                rhs = self.e @ fd + (self.rhs_box[:, None] * self.e) @ hub
                Hm = np.array([[np.polyval(self.taps_m[k, j][::-1], z) for j in range(nm)] for k in range(nm)])
                H = H + self.reaction.T @ Hm @ rhs
            out[n] = np.polyval(self.band[::-1], z) * H
        return out

    def delay_s(self, f_hz: float = 1000.0, axis: int = 2) -> float:
        """The compensated force's delay at ``f_hz`` (s), measured as the group delay of
        the whole discrete box path of ``axis`` (the other paths share its phase inside
        the band); the design makes it the same at every frequency: ``delay_samples`` / fs."""
        h = 1e-3 * max(f_hz, 10.0)
        ph = np.unwrap(np.angle(self.response(np.array([f_hz - h, f_hz + h]))[:, axis, 3 + axis]))
        return float(-(ph[1] - ph[0]) / (2 * np.pi * 2 * h))

    def target(self, f_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
        """The continuous-time estimator the filter stands for, (n_f, 3, 6)
        (:func:`estimator_response` of the filter's own wheel)."""
        return estimator_response(self.axle, f_hz)

    # --- processing -----------------------------------------------------------------------
    def process(self, f_dyn_n: NDArray[np.float64], a_box_m_s2: NDArray[np.float64]) -> NDArray[np.float64]:
        """Compensated force (n x 3 n_wheels) from the dynamometer readings and the ABA
        readings (both n x 3 n_wheels)."""
        f = np.asarray(f_dyn_n, dtype=np.float64)
        x = np.hstack([f, np.asarray(a_box_m_s2, dtype=np.float64)])
        k = f.shape[1]
        return self.process_columns(x, np.arange(k), np.arange(k, 2 * k))

    def process_columns(self, x: NDArray[np.float64], cols_dyn: NDArray[np.int64],
                        cols_box: NDArray[np.int64]) -> NDArray[np.float64]:
        """The same, reading the dynamometer and ABA columns from one block of readings.
        The first sample of the first block sets every state to that sample's steady
        state (the filters start settled, as the DAQ's do)."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        cd, cb = np.asarray(cols_dyn, np.int64), np.asarray(cols_box, np.int64)
        if cd.size != 3 * self.n_wheels:
            raise ValueError(f"expected {3 * self.n_wheels} dynamometer columns, got {cd.size}")
        if x.shape[0] and not self.started:
            for w, (hf, hb, hh, hr, hu) in enumerate(self._hist):
                f0, b0 = x[0, cd[3 * w:3 * w + 3]], x[0, cb[3 * w:3 * w + 3]]
                h0 = b0 + self.taps_r.sum(axis=1) * f0
                r0 = self.e @ f0 + self.rhs_box * (self.e @ h0)
                acc0 = self.taps_m.sum(axis=2) @ r0 if r0.size else np.zeros(0)
                hf[:] = f0[:, None]
                hb[:] = b0[:, None]
                hh[:] = h0[:, None]
                hr[:] = r0[:, None]
                hu[:] = (f0 + self.mass * h0 + self.reaction.T @ acc0)[:, None]
            self.started = True
        y = np.empty((x.shape[0], cd.size))
        for w, (hf, hb, hh, hr, hu) in enumerate(self._hist):
            modal_compensation(x, cd[3 * w:3 * w + 3], cb[3 * w:3 * w + 3], self.taps_r, self.delay_r, self.mass,
                               self.e, self.rhs_box, self.reaction, self.taps_m, self.delay_m, self.band,
                               hf, hb, hh, hr, hu, y, 3 * w)
        return y

    def clip_window(self, clipped: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Per compensated sample (n x 3 n_wheels): whether any input sample its FIR
        window reads was clipped (``clipped``: dynamometer or box, per axis; an axis
        also reads the axes its wheel's hub-riding modes couple it to); streaming."""
        c = np.asarray(clipped, np.bool_)
        L = self.hist_clip.shape[1]
        if not c.any() and not self.hist_clip.any():  # the usual case: nothing clipped
            if c.shape[0]:
                self.hist_clip[:] = False
            return np.zeros(c.shape, np.bool_)
        ext = np.concatenate([self.hist_clip.T, c]).astype(np.int64)
        cs = np.concatenate([np.zeros((1, c.shape[1]), np.int64), np.cumsum(ext, axis=0)])
        n = c.shape[0]
        out = (cs[L + 1:L + 1 + n] - cs[:n]) > 0
        self.hist_clip[:] = ext[ext.shape[0] - L:].T.astype(np.bool_)
        if self.e.shape[0]:  # axis a reads axis b where a mode moves along both
            out = np.hstack([out[:, 3 * w:3 * w + 3].astype(np.int64) @ self.reads.T.astype(np.int64) > 0
                             for w in range(self.n_wheels)])
        return out
