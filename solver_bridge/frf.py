"""Frequency-domain solution of the track: hammer-test accelerances and their peaks.

Each frequency is a direct sparse solve of

    [K_resilient + (1 + i*eta) K_steel + i*omega*C - omega^2 M] x = f

with the discrete (non-proportional) viscous dampers of fastenings, pads and joints as
they are, and a hysteretic loss factor eta on the steel. Nothing is reduced to modes,
so the FRF is exact for the FE model at every frequency.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from solver_bridge.substructure import CondensedRail, on_shared_pattern
from solver_bridge.track_model import ALL_PARTS, DOF_PER_NODE, STEEL_PARTS, TrackModel

DIRECTIONS = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}
# where the hammer strikes and the accelerometer sits, per direction (BRIEF section 2)
HAMMER_POINT = {"x": "neutral", "y": "gauge", "z": "head"}


class _SharedPattern:
    """K_steel, K_resilient, C and M laid on one sparsity pattern, so the dynamic
    stiffness at any frequency is a vector operation on the data arrays."""

    def __init__(self, model: TrackModel) -> None:
        mats = [model.steel_stiffness(), model.resilient_stiffness(), model.damping(), model.mass()]
        pattern, self.data = on_shared_pattern(mats)
        self.indices = pattern.indices
        self.indptr = pattern.indptr
        self.n = model.ndof
        self.eta = model.params.material.loss_factor

    def dynamic_stiffness(self, omega: float) -> sp.csc_matrix:
        ks, kr, c, m = self.data
        data = kr + (1.0 + 1j * self.eta) * ks + (1j * omega) * c - (omega * omega) * m
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))


def _cached(model: TrackModel, key: str, build):  # type: ignore[no-untyped-def]
    """A per-model derived object, built on first use and kept in the model's cache."""
    obj = model._cache.get(key)
    if obj is None:
        obj = model._cache[key] = build(model)
    return obj


def _pattern(model: TrackModel) -> _SharedPattern:
    return _cached(model, "pattern", _SharedPattern)


def forced_response(model: TrackModel, load: NDArray[np.float64], freq_hz: float) -> NDArray[np.complex128]:
    """Complex displacement (m per N) of every DOF under a unit harmonic load vector."""
    a = _pattern(model).dynamic_stiffness(2.0 * np.pi * freq_hz)
    return spla.splu(a).solve(load.astype(np.complex128))


def condensed_rail(model: TrackModel) -> CondensedRail:
    """The model's exact sleeper condensation onto the rail (built once per model)."""
    return _cached(model, "condensed", CondensedRail)


def collocated_receptances(model: TrackModel, loads: NDArray[np.float64], freqs_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
    """(n_freq, k) point receptances (m/N) of k rail load vectors at once (one
    factorisation per frequency for all of them)."""
    return condensed_rail(model).receptances(loads, loads, np.asarray(freqs_hz, float))


def point_receptance(
    model: TrackModel, load: NDArray[np.float64], response: NDArray[np.float64], freqs_hz: NDArray[np.float64]
) -> NDArray[np.complex128]:
    """Receptance ``response . x`` (m/N) under the unit load vector, at each frequency.

    Loads and responses on the rail go through the exact sleeper condensation
    (:mod:`solver_bridge.substructure`); anything else through the full sparse LU.
    """
    n_r = DOF_PER_NODE * model.mesh.n_rail_block_nodes
    if not (np.any(load[n_r:]) or np.any(response[n_r:])):
        return condensed_rail(model).receptance(load, response, np.asarray(freqs_hz, float))
    pat = _pattern(model)
    f = load.astype(np.complex128)
    out = np.empty(len(freqs_hz), dtype=np.complex128)
    for i, fr in enumerate(freqs_hz):
        lu = spla.splu(pat.dynamic_stiffness(2.0 * np.pi * float(fr)))
        out[i] = response @ lu.solve(f)
    return out


def hammer_vectors(model: TrackModel, direction: str, sleeper: int) -> NDArray[np.float64]:
    """Load (= response, collocated) vector of a hammer hit over ``sleeper`` (1-based)."""
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be x, y or z, got {direction!r}")
    node = int(model.mesh.rail_node_at_sleeper[sleeper - 1])
    return model.point_vector(node, model.rail_point_offset(HAMMER_POINT[direction]), DIRECTIONS[direction])


@dataclass(frozen=True)
class Peak:
    """A characteristic peak of an accelerance: frequency, magnitude, mode type."""

    f_hz: float
    mag: float
    mode: str
    energy_shares: dict[str, float]
    wavelength_m: float | None

    def as_dict(self) -> dict[str, object]:
        return {
            "f_hz": self.f_hz,
            "mag": self.mag,
            "mode": self.mode,
            "wavelength_m": self.wavelength_m,
            "strain_energy_shares": self.energy_shares,
        }


@dataclass(frozen=True)
class HammerResult:
    direction: str
    sleeper: int
    frequencies_hz: NDArray[np.float64]
    accelerance: NDArray[np.complex128]  # (m/s^2)/N
    peaks: list[Peak]

    def as_dict(self) -> dict[str, object]:
        return {
            "direction": self.direction,
            "sleeper": self.sleeper,
            "frequencies_hz": self.frequencies_hz.tolist(),
            "accelerance_mag": np.abs(self.accelerance).tolist(),
            "accelerance_phase_rad": np.angle(self.accelerance).tolist(),
            "peaks": [p.as_dict() for p in self.peaks],
        }


def frequency_grid(fmin_hz: float, fmax_hz: float, n: int) -> NDArray[np.float64]:
    """Log-spaced grid: constant relative resolution, as peaks are judged in percent."""
    return np.geomspace(fmin_hz, fmax_hz, n)


def find_accelerance_peaks(
    freqs_hz: NDArray[np.float64], accelerance: NDArray[np.complex128], prominence_db: float = 1.0
) -> list[tuple[float, float]]:
    """Peaks of |accelerance| as (frequency, magnitude), refined by a parabola through
    the three samples around each maximum in (log f, dB)."""
    db = 20.0 * np.log10(np.abs(accelerance))
    from scipy.signal import find_peaks  # here: scipy.signal costs seconds at import

    idx, _ = find_peaks(db, prominence=prominence_db)
    out = []
    lf = np.log(freqs_hz)
    for i in idx:
        if 0 < i < len(db) - 1:
            y0, y1, y2 = db[i - 1], db[i], db[i + 1]
            den = y0 - 2 * y1 + y2
            d = 0.5 * (y0 - y2) / den if den < 0 else 0.0
            d = float(np.clip(d, -1.0, 1.0))
            step = 0.5 * (lf[i + 1] - lf[i - 1])
            f = float(np.exp(lf[i] + d * step))
            mag = float(10 ** ((y1 - 0.25 * (y0 - y2) * d) / 20.0))
        else:
            f, mag = float(freqs_hz[i]), float(np.abs(accelerance[i]))
        out.append((f, mag))
    return out


def energy_shares(model: TrackModel, x: NDArray[np.complex128]) -> dict[str, float]:
    """Share of time-averaged strain energy per component for a complex response x."""
    e = {p: float(np.real(np.vdot(x, model.K[p] @ x))) for p in ALL_PARTS}
    tot = sum(e.values()) or 1.0
    return {p: e[p] / tot for p in ALL_PARTS}


def kinetic_shares(model: TrackModel, x: NDArray[np.complex128]) -> dict[str, float]:
    """Share of kinetic energy in rail and sleepers, and the rail's per component
    (x, y, z translations, torsion about the rail axis)."""
    out: dict[str, float] = {}
    tot = 0.0
    for p in STEEL_PARTS:
        out[p] = float(np.real(np.vdot(x, model.M[p] @ x)))
        tot += out[p]
    for comp, name in ((0, "rail_x"), (1, "rail_y"), (2, "rail_z"), (3, "rail_torsion")):
        xc = np.zeros_like(x)
        d = model.rail_dofs(comp)
        xc[d] = x[d]
        out[name] = float(np.real(np.vdot(xc, model.M["rail"] @ xc)))
    tot = tot or 1.0
    return {k: v / tot for k, v in out.items()}


def dominant_wavelengths(arc_m: NDArray[np.float64], u: NDArray[np.complex128], circumference_m: float) -> list[float | None]:
    """Dominant wavelength (m) of fields along the ring, from their ring harmonics.

    ``u`` is (n_points,) or (n_points, n_fields). Harmonics n and -n are summed
    (standing and travelling waves alike); n = 0 means no wavelength (the whole rail
    moves together), returned as None.
    """
    u2 = u.reshape(u.shape[0], -1)
    order = np.argsort(arc_m)
    s = arc_m[order]
    v = u2[order]
    ds = np.diff(np.concatenate([s, [s[0] + circumference_m]]))
    w = 0.5 * (ds + np.roll(ds, 1))
    n = np.arange(0, max(1, len(s) // 2) + 1)
    ph = np.exp(-2j * np.pi * np.outer(n, s) / circumference_m)
    wv = w[:, None] * v
    power = np.abs(ph @ wv) ** 2 + np.abs(np.conj(ph) @ wv) ** 2
    power[0] *= 0.5
    k = np.argmax(power, axis=0)
    return [None if kk == 0 else circumference_m / int(kk) for kk in k]


def dominant_wavelength(arc_m: NDArray[np.float64], u: NDArray[np.complex128], circumference_m: float) -> float | None:
    """Dominant wavelength (m) of one field along the ring (see :func:`dominant_wavelengths`)."""
    return dominant_wavelengths(arc_m, u, circumference_m)[0]


def classify_mode(
    direction: str, strain: dict[str, float], kinetic: dict[str, float], wavelength_m: float | None, span_m: float
) -> str:
    """Name a mode from where its strain energy lies and how the rail moves."""
    groups = {
        "pads": strain["pad"],
        "fastenings": strain["fastening_clipped"] + strain["fastening_unclipped"],
        "sleepers": strain["sleeper"],
        "rail": strain["rail"] + strain["joint"],
    }
    top = max(groups, key=groups.__getitem__)
    lam = f", wavelength {wavelength_m:.3g} m ({wavelength_m / span_m:.1f} spans)" if wavelength_m else ""
    pinned = wavelength_m is not None and abs(wavelength_m / (2.0 * span_m) - 1.0) < 0.25
    if direction == "z":
        if top == "pads":
            return "full-track vertical resonance: rail and sleepers in phase on the pads"
        if top == "sleepers":
            return "sleeper vertical bending"
        if top == "fastenings":
            return "rail vertical resonance: rail against sleepers on the fastenings" + lam
        return ("vertical pinned-pinned resonance" if pinned else "rail vertical bending") + lam
    if direction == "y":
        torsional = kinetic.get("rail_torsion", 0.0) > 0.5 * kinetic.get("rail_y", 0.0)
        if top == "pads":
            return "full-track lateral resonance on the pads"
        if top == "sleepers":
            return "sleeper lateral (in-plane) bending"
        if top == "fastenings":
            return ("rail lateral torsion on the fastenings" if torsional else "rail lateral resonance on the fastenings") + lam
        if pinned:
            return "lateral pinned-pinned resonance" + lam
        return ("rail lateral torsion" if torsional else "rail lateral bending") + lam
    if top == "pads":
        return "sleeper longitudinal translation / in-plane rotation on the pads"
    if top == "sleepers":
        return "sleeper in-plane bending"
    if top == "fastenings":
        return "rail longitudinal resonance on the fastenings" + lam
    return "rail longitudinal compression" + lam


def describe_peak(model: TrackModel, load: NDArray[np.float64], direction: str, f_hz: float, mag: float) -> Peak:
    """Classify a peak by the operating deflection shape at its frequency."""
    x = forced_response(model, load, f_hz)
    strain = energy_shares(model, x)
    kin = kinetic_shares(model, x)
    comp = {"x": 0, "y": 1, "z": 2}[direction]
    u = x[model.rail_dofs(comp)]
    lam = dominant_wavelength(model.mesh.rail_arc_m, u, model.mesh.circumference_m)
    span = model.mesh.circumference_m / model.params.layout.n_sleepers
    return Peak(f_hz, mag, classify_mode(direction, strain, kin, lam, span), strain, lam)


def hammer(
    model: TrackModel,
    direction: str,
    sleeper: int | None = None,
    fmin_hz: float = 100.0,
    fmax_hz: float = 10000.0,
    n_freq: int = 1000,
    describe: bool = True,
    prominence_db: float = 1.0,
) -> HammerResult:
    """Virtual hammer test: collocated accelerance at the rail over ``sleeper``."""
    sleeper = model.params.layout.sensor_sleeper if sleeper is None else sleeper
    b = hammer_vectors(model, direction, sleeper)
    f = frequency_grid(fmin_hz, fmax_hz, n_freq)
    rec = point_receptance(model, b, b, f)
    acc = -((2.0 * np.pi * f) ** 2) * rec
    raw = find_accelerance_peaks(f, acc, prominence_db)
    peaks = [describe_peak(model, b, direction, fp, mp) if describe else Peak(fp, mp, "", {}, None) for fp, mp in raw]
    return HammerResult(direction, sleeper, f, acc, peaks)
