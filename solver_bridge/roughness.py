"""Wheel and rail roughness profiles, the contact filter and the joint dips.

Synthetic roughness is a random-phase sum with a 1/3-octave band spectrum that falls
``slope_db_per_decade`` towards short wavelengths from ``level_db_re_1um`` at 0.1 m,
periodic over the ring (rail) and over the wheel's circumference (wheel), each half
of the combined level. A measured rail profile can replace the rail part (CSV: arc
position m, roughness m).

Contact filter: a patch of semi-axis a in the rolling direction averages roughness
shorter than itself away. The pressure-weighted average over the elliptic pressure
(Remington's one-dimensional filter) multiplies each wavenumber k by 2 J1(k a)/(k a),
which at 13 km/h and a = 1 mm puts the drop above about 2 kHz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.special import j1

from solver_bridge.rolling_parameters import Roughness


class RoughnessError(ValueError):
    """A roughness profile file is unusable (message names the file)."""


@dataclass(frozen=True)
class Profile:
    """A periodic profile sampled at ``dx_m``: height (m, positive = up on the rail)."""

    height_m: NDArray[np.float64]
    dx_m: float

    @property
    def length_m(self) -> float:
        return self.height_m.size * self.dx_m

    def at(self, x_m: NDArray[np.float64]) -> NDArray[np.float64]:
        n = self.height_m.size
        u = np.mod(np.asarray(x_m, float), self.length_m) / self.dx_m
        i = np.floor(u).astype(np.int64) % n
        f = u - np.floor(u)
        return (1 - f) * self.height_m[i] + f * self.height_m[(i + 1) % n]


def band_level_db(wavelength_m: NDArray[np.float64], rough: Roughness) -> NDArray[np.float64]:
    return rough.level_db_re_1um + rough.slope_db_per_decade * np.log10(np.asarray(wavelength_m) / 0.1)


def synthetic_profile(length_m: float, rough: Roughness, seed: int, level_offset_db: float = 0.0,
                      dx_m: float = 2e-4) -> Profile:
    """Random-phase periodic profile whose 1/3-octave band levels follow the spectrum."""
    n = int(round(length_m / dx_m))
    n += n % 2
    dx = length_m / n
    k_idx = np.arange(1, n // 2)
    lam = length_m / k_idx
    band = (lam >= rough.shortest_wavelength_m) & (lam <= rough.longest_wavelength_m)
    # 1/3-octave band rms (m) spread evenly over the harmonics inside each band
    level = band_level_db(lam, rough) + level_offset_db
    rms_band = 1e-6 * 10.0 ** (level / 20.0)
    harmonics_per_band = np.maximum((2 ** (1 / 6) - 2 ** (-1 / 6)) * length_m / lam, 1.0)
    amp = np.where(band, rms_band * math.sqrt(2.0) / np.sqrt(harmonics_per_band), 0.0)
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0.0, 2 * np.pi, k_idx.size)
    spec = np.zeros(n // 2 + 1, dtype=complex)
    spec[1 : n // 2] = 0.5 * n * amp * np.exp(1j * phase)
    return Profile(np.fft.irfft(spec, n), dx)


def contact_filtered(profile: Profile, semi_axis_m: float) -> Profile:
    """The profile seen through a patch of rolling semi-axis ``semi_axis_m``."""
    n = profile.height_m.size
    k = 2 * np.pi * np.fft.rfftfreq(n, profile.dx_m)
    ka = k * semi_axis_m
    h = np.ones_like(ka)
    nz = ka > 1e-12
    h[nz] = 2.0 * j1(ka[nz]) / ka[nz]
    return Profile(np.fft.irfft(np.fft.rfft(profile.height_m) * h, n), profile.dx_m)


def add_joint_dips(profile: Profile, joint_arcs_m: NDArray[np.float64], depth_m: float, length_m: float) -> Profile:
    """Cosine dips of ``depth_m`` over ``length_m`` centred on each joint."""
    x = np.arange(profile.height_m.size) * profile.dx_m
    h = profile.height_m.copy()
    L = profile.length_m
    for s in joint_arcs_m:
        d = np.mod(x - s + 0.5 * L, L) - 0.5 * L
        inside = np.abs(d) < 0.5 * length_m
        h[inside] -= 0.5 * depth_m * (1 + np.cos(2 * np.pi * d[inside] / length_m))
    return Profile(h, profile.dx_m)


def load_profile_csv(path: str | Path, required_length_m: float, ring_length_m: float) -> Profile:
    """Measured rail roughness: CSV rows ``arc_m, height_m`` at a constant step.

    The profile must cover the distance the wheels roll, or the whole ring (then it
    repeats every lap)."""
    p = Path(path)
    try:
        data = np.loadtxt(p, delimiter=",", comments="#", ndmin=2, skiprows=_header_rows(p))
    except OSError as exc:
        raise RoughnessError(f"{p}: cannot read roughness profile ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise RoughnessError(f"{p}: not a CSV of arc_m,height_m ({exc})") from None
    if data.shape[1] < 2 or data.shape[0] < 4:
        raise RoughnessError(f"{p}: needs at least 4 rows of arc_m,height_m")
    if not np.all(np.isfinite(data[:, :2])):
        row = int(np.argmax(~np.all(np.isfinite(data[:, :2]), axis=1)))
        raise RoughnessError(f"{p}: row {row + 1}: NaN or infinite value in the roughness profile")
    x, h = data[:, 0], data[:, 1]
    dx = np.diff(x)
    if np.any(dx <= 0) or np.ptp(dx) > 1e-6 * max(abs(dx.mean()), 1e-12) + 1e-9:
        raise RoughnessError(f"{p}: arc positions must increase at a constant step")
    length = float(x[-1] - x[0] + dx.mean())
    if length + 1e-9 < min(required_length_m, ring_length_m):
        raise RoughnessError(
            f"{p}: profile covers {length:.3f} m, the run needs {min(required_length_m, ring_length_m):.3f} m"
        )
    if np.max(np.abs(h)) > 0.01:
        raise RoughnessError(f"{p}: roughness above 10 mm; heights must be in metres")
    return Profile(h.astype(float), float(dx.mean()))


def _header_rows(p: Path) -> int:
    try:
        with p.open() as fh:
            first = fh.readline()
    except OSError:
        return 0
    try:
        [float(v) for v in first.split(",")[:2]]
        return 0
    except ValueError:
        return 1
