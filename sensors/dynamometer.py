"""The wheel assembly's dynamometer and the optional inertia-compensation filter.

What the rig's dynamometer measures: the force in the load path between the wheel
(with its stub axle) and the axle box, i.e. the contact force minus the inertia force
of the mass between contact and sensor,

    F_dyn = F_contact - m_below * a_wheel      (per axis, m_below = wheel and stub axle)

so it follows the contact force at low frequency, reads a little low at P2 (where the
whole unsprung mass moves together), and falls away above the axle-bending mode
(~1.2 kHz), where the wheel moves much more than the box it is measured against.

Inertia compensation, as a rig could build it, from *measured* signals only: the
dynamometer force itself and the axle-box accelerometers. The axle (stiffness k and
damping c per axis, known from the wheel assembly's modal test: k = m (2 pi f_axle)^2)
carries F_dyn, so the wheel's motion relative to the box is F_dyn / (k + c s):

    a_wheel ~ a_box + s^2 F_dyn / (k + c s)
    F_comp  = F_dyn + m_below * a_wheel

The s^2 / (k + c s) term grows with frequency, so the filter is band-limited by a
second-order Butterworth low-pass (default 9 kHz, above the analysis band's peaks and
below the DAQ Nyquist) applied to the whole correction; it is implemented in the DAQ's
sample domain by the bilinear transform with the band edge pre-warped, and its delay
is the low-pass's group delay (about 25 us at 1 kHz), reported by :meth:`group_delay_s`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from sensors.iir import cascade_pairs, stack_sections
from solver_bridge.schema import ParameterError, param


@dataclass(frozen=True)
class DynamometerParameters:
    """Mass between contact and sensor, and the compensation's own parameters."""

    mass_below_kg: float = param(3.5, unit="kg", lo=0.0, hi=100.0, doc="wheel and stub axle (the rig's wheel assembly)")
    compensation: bool = False
    comp_mass_kg: float = param(3.5, unit="kg", lo=0.0, hi=100.0, doc="mass the compensation adds back")
    comp_axle_bending_hz: float = param(1235.0, unit="Hz", lo=10.0, hi=50e3, doc="x and z, from the modal test")
    comp_axle_lateral_hz: float = param(1800.0, unit="Hz", lo=10.0, hi=50e3)
    comp_axle_damping_ratio: float = param(0.02, lo=0.0, hi=1.0)
    comp_lowpass_hz: float = param(9000.0, unit="Hz", lo=100.0, hi=50e3)


def measured_force(contact_force_n: NDArray[np.float64], wheel_centre_accel_m_s2: NDArray[np.float64],
                   p: DynamometerParameters) -> NDArray[np.float64]:
    """The physical reading of the dynamometer (n x 3), before its DAQ chain."""
    return np.asarray(contact_force_n) - p.mass_below_kg * np.asarray(wheel_centre_accel_m_s2)


class InertiaCompensation:
    """Streaming compensation filter at sample rate ``fs_hz``: three axes per wheel,
    ``n_wheels`` wheels side by side (columns x, y, z of wheel 1, then wheel 2, ...), so
    both wheels share one pass of the compiled cascade."""

    def __init__(self, fs_hz: float, p: DynamometerParameters, n_wheels: int = 1) -> None:
        if not 1 <= n_wheels <= 2:
            raise ValueError(f"n_wheels must be 1 or 2, got {n_wheels}")
        self.fs = fs_hz
        self.n_wheels = n_wheels
        self.p = p
        if p.comp_lowpass_hz >= 0.5 * fs_hz:
            raise ParameterError("dynamometer.comp_lowpass_hz",
                                 f"{p.comp_lowpass_hz:g} Hz must be below the DAQ's Nyquist frequency {0.5 * fs_hz:g} Hz")
        m = p.comp_mass_kg
        self.sos_force = []
        self.sos_box = []
        wl = 2 * math.pi * p.comp_lowpass_hz
        # pre-warp the low-pass edge for the bilinear map
        wl_w = 2 * fs_hz * math.tan(wl / (2 * fs_hz))
        lp_num = np.array([wl_w**2])
        lp_den = np.array([1.0, math.sqrt(2.0) * wl_w, wl_w**2])
        for f_axle in (p.comp_axle_bending_hz, p.comp_axle_lateral_hz, p.comp_axle_bending_hz):
            w = 2 * math.pi * f_axle
            k = m * w * w
            c = 2.0 * p.comp_axle_damping_ratio * math.sqrt(k * m) if m > 0 else 0.0
            # correction on F_dyn: m s^2 / (k + c s) times the low-pass
            num = np.polymul([m, 0.0, 0.0], lp_num)
            den = np.polymul([c, k], lp_den)
            bz, az = signal.bilinear(num, den, fs_hz)
            self.sos_force.append(signal.tf2sos(bz, az))
            bz2, az2 = signal.bilinear(lp_num * m, lp_den, fs_hz)
            self.sos_box.append(signal.tf2sos(bz2, az2))
        # one cascade per input channel: F_dyn x, y, z (per wheel), then a_box x, y, z (per wheel)
        self.sos = stack_sections(self.sos_force * n_wheels + self.sos_box * n_wheels)
        self.zi = np.zeros((6 * n_wheels, self.sos.shape[1], 2))

    def process(self, f_dyn_n: NDArray[np.float64], a_box_m_s2: NDArray[np.float64]) -> NDArray[np.float64]:
        """Compensated force (n x 3 n_wheels) from the dynamometer readings and the ABA
        readings (both n x 3 n_wheels)."""
        f = np.asarray(f_dyn_n, dtype=np.float64)
        x = np.hstack([f, np.asarray(a_box_m_s2, dtype=np.float64)])
        k = f.shape[1]
        return self.process_columns(x, np.arange(k), np.arange(k, 2 * k))

    def process_columns(self, x: NDArray[np.float64], cols_dyn: NDArray[np.int64],
                        cols_box: NDArray[np.int64]) -> NDArray[np.float64]:
        """The same, reading the dynamometer and ABA columns from one block of readings."""
        out = np.empty((x.shape[0], len(cols_dyn)))
        cascade_pairs(x, np.asarray(cols_dyn, np.int64), np.asarray(cols_box, np.int64), self.sos, self.zi, out)
        return out

    def group_delay_s(self, f_hz: float) -> float:
        """Group delay of the band-limiting low-pass at ``f_hz`` (the filter's delay)."""
        wl = 2 * math.pi * self.p.comp_lowpass_hz
        b, a = [wl**2], [1.0, math.sqrt(2.0) * wl, wl**2]
        w, gd = signal.group_delay((*signal.bilinear(b, a, self.fs),), w=[f_hz], fs=self.fs)
        return float(gd[0] / self.fs)
