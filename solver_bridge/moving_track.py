"""The track as a rolling wheel sees it: the rail head's 3 x 3 receptance at the contact,
as a rational function of frequency whose poles are shared along the whole ring and
whose residues vary with the contact's position (issue 21: the fast rolling model's
track).

    G(x, s) ~ sum_n [R_n(x) / (s - p_n) + R_n(x)* / (s - p_n*)] + D(x)

fitted (:mod:`solver_bridge.vector_fitting`) to the exact rolling model's own receptance
(the kept modes with their diagonal damping, :mod:`solver_bridge.track_modal`), so a change
to the track carries over. The residues are tabulated every ``position_step_m`` round the
ring (on the rail's nodes, finer across the joints) and interpolated linearly in between.

In time, each pole holds a 3-vector state driven by the contact force, ``z' = p z + F``,
and the rail's displacement at the contact is ``u = sum 2 Re(R(x(t)) z) + D(x(t)) F``: the
*moving-frame* form, in which the force's past is read through the receptance at the
contact's present position. It neglects how far the contact moved while the track
remembers the force, (x(t) - x(tau)) dG/dx_source; at the rig's speeds that distance is
millimetres against a span of 125 mm (measured against the exact modes in
``bench/moving_track.py``). The residues' position table must be fine, though: the
longitudinal components change within millimetres over a seat (the head's x comes from
the rail's slope): under a moving load a 7.8 mm table put 2-7 dB errors into them, a 2.6
mm one still 1.5-3.6 dB in single bands; 1.2 mm (13 per rail element) holds 0.9 dB.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from solver_bridge.first_order_hold import modal_foh
from solver_bridge.track_modal import ModalTrack
from solver_bridge.vector_fitting import evaluate, fit_residues, relocate_poles, starting_poles

# the packed symmetric 3 x 3: xx, yy, zz, xy, xz, yz
PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
_FIT_VERSION = 2
STATIC_WEIGHT = 2e1  # the static sample's weight over a dynamic one's


@dataclass(frozen=True)
class MovingTrack:
    """Shared poles (rad/s; one entry per conjugate pair, real poles after), the residues
    ``residues[position, pole, component]`` (m/N per s, components as ``PAIRS``) and the
    constant ``constant[position, component]`` (m/N) at the arcs ``positions_m``
    (ascending, from 0, round a ring of ``circumference_m``)."""

    poles: NDArray[np.complex128]
    residues: NDArray[np.complex128]
    constant: NDArray[np.float64]
    positions_m: NDArray[np.float64]
    circumference_m: float
    band_hz: tuple[float, float]

    @property
    def n_positions(self) -> int:
        return int(self.residues.shape[0])

    def at(self, arc_m: float) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
        """Residues (n_poles, 6) and constant (6,) at an arc, interpolated linearly."""
        x = float(np.mod(arc_m, self.circumference_m))
        i = int(np.searchsorted(self.positions_m, x, side="right")) - 1
        j = (i + 1) % self.n_positions
        x1 = self.positions_m[j] if j else self.circumference_m
        a = (x - self.positions_m[i]) / (x1 - self.positions_m[i])
        return ((1 - a) * self.residues[i] + a * self.residues[j],
                (1 - a) * self.constant[i] + a * self.constant[j])

    def receptance(self, arc_m: float, f_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
        """(F, 3, 3) receptance (m/N) at ``arc_m`` as the fitted model gives it."""
        r, d = self.at(arc_m)
        packed = evaluate(2j * np.pi * np.asarray(f_hz, float), self.poles, r, d)
        return unpack(packed)


def unpack(packed: NDArray) -> NDArray:
    """(..., 6) packed components -> (..., 3, 3) symmetric."""
    out = np.empty(packed.shape[:-1] + (3, 3), dtype=packed.dtype)
    for c, (i, j) in enumerate(PAIRS):
        out[..., i, j] = out[..., j, i] = packed[..., c]
    return out


@dataclass(frozen=True)
class Patch:
    """The contact patch's view of the rail, as the exact kernel takes it: point shapes at
    knots ``knot_m`` apart within the half-length ``half_length_m`` averaged with the
    Hertz weight sqrt(1 - (x / a)^2) (0: the point itself)."""

    half_length_m: float = 0.0
    knot_m: float = 5e-4

    def offsets_and_weights(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        a = self.half_length_m
        n = int(np.floor(a / self.knot_m)) if a > 0 else 0
        x = np.arange(-n, n + 1) * self.knot_m
        w = np.sqrt(np.clip(1.0 - (x / a) ** 2, 0.0, None)) if a > 0 else np.ones(1)
        return x, w / w.sum()


class _PatchShapes:
    """The patch's averaged shape at each kernel knot, computed once per knot."""

    def __init__(self, track: ModalTrack, patch: Patch) -> None:
        self.track, self.knot = track, patch.knot_m
        self.dx, self.wt = patch.offsets_and_weights()
        self.cache: dict[int, NDArray[np.float64]] = {}

    def knot_shape(self, i: int) -> NDArray[np.float64]:
        if i not in self.cache:
            self.cache[i] = sum(w * self.track.head_shape(float(i * self.knot + d)) for d, w in zip(self.dx, self.wt))
        return self.cache[i]

    def at(self, arc_m: float) -> NDArray[np.float64]:
        u = float(arc_m) / self.knot
        i = int(np.floor(u))
        al = u - i
        return self.knot_shape(i) if al == 0.0 else (1 - al) * self.knot_shape(i) + al * self.knot_shape(i + 1)


def contact_shapes(track: ModalTrack, arcs_m: NDArray[np.float64], patch: Patch = Patch()) -> NDArray[np.float64]:
    """(n, 3, n_modes) rail-head shapes the contact patch sees at the arcs, as the exact
    kernel takes them: the patch's average centred on each knot (knot i at arc
    i * knot_m), linear between the two knots about the arc."""
    shapes = _PatchShapes(track, patch)
    return np.array([shapes.at(a) for a in arcs_m])


def _modal_sum(P: NDArray[np.float64], inv: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """(F, n) sum over modes of the shape products P (n, modes) times inv (modes, F)."""
    return (P @ inv.real + 1j * (P @ inv.imag)).T


def exact_receptance(track: ModalTrack, arcs_m: NDArray[np.float64], f_hz: NDArray[np.float64],
                     patch: Patch = Patch()) -> NDArray[np.complex128]:
    """(F, n, 6) packed receptance of the kept modes at the rail head over the arcs, with
    their diagonal damping: what the exact rolling kernel integrates."""
    w = 2 * np.pi * np.asarray(f_hz, float)
    inv = 1.0 / (track.omega[:, None] ** 2 - w[None] ** 2 + 2j * (track.zeta * track.omega)[:, None] * w[None])
    S = contact_shapes(track, arcs_m, patch)
    out = np.empty((w.size, len(arcs_m), 6), dtype=complex)
    for c, (i, j) in enumerate(PAIRS):
        out[:, :, c] = _modal_sum(S[:, i, :] * S[:, j, :], inv)
    return out


def _weights(H: NDArray[np.complex128]) -> NDArray[np.float64]:
    """Relative weights (F, n, 6): a diagonal component by its own level, an off-diagonal
    one by the geometric mean of its two diagonals (so a weak coupling is fitted to what it
    adds to the response, not to its own tiny level)."""
    mag = np.abs(H[..., :3])
    W = np.empty(H.shape)
    for c, (i, j) in enumerate(PAIRS):
        W[..., c] = 1.0 / np.sqrt(mag[..., i] * mag[..., j])
    return W


def fit_moving_track(
    track: ModalTrack,
    n_pairs: int = 40,
    position_step_m: float = 1.25e-3,
    band_hz: tuple[float, float] = (50.0, 12000.0),
    n_freq: int = 400,
    pole_positions: int = 64,
    n_iter: int = 8,
    patch: Patch = Patch(),
    joints_arc_m: tuple[float, ...] = (),
    progress: Callable[[str], None] | None = None,
) -> MovingTrack:
    """Fit the moving track: poles relocated on ``pole_positions`` positions spread round
    the ring (each at its own place within its span), then every tabulated position's
    residues by weighted least squares with those poles fixed. Within a few millimetres
    of each joint in ``joints_arc_m`` the table goes down to the patch's knots: across a
    joint the rail is cut, and the receptance changes over the patch's length."""
    C = track.circumference_m
    n_pos = max(int(round(C / position_step_m)), 2)
    n_el = track.elem_length_m.size
    if np.ptp(track.elem_length_m) < 1e-9 * C:
        # the table's positions on the rail's nodes, where the receptance has its kinks (a
        # seat's spring acts at a node; the head's longitudinal motion is linear in between)
        n_pos = n_el * max(int(round(n_pos / n_el)), 1)
    step = C / n_pos
    positions = list(np.arange(n_pos) * step)
    reach = patch.half_length_m + 4.0 * patch.knot_m
    for xj in joints_arc_m:
        # the kernel's own knots about the joint
        k0, k1 = int(np.floor((xj - reach) / patch.knot_m)), int(np.ceil((xj + reach) / patch.knot_m))
        positions += list(np.mod(np.arange(k0, k1 + 1) * patch.knot_m, C))
    positions = np.unique(np.round(np.asarray(positions), 12))
    n_pos = positions.size
    f = np.geomspace(band_hz[0], band_hz[1], n_freq)
    s = 2j * np.pi * f
    # the pole set: positions at an irrational fraction of the ring apart, so they fall at
    # every place within a span and near every kind of seat
    golden = (np.sqrt(5.0) - 1.0) / 2.0
    arcs_p = np.mod(np.arange(pole_positions) * golden * C, C)
    Hp = exact_receptance(track, arcs_p, f, patch)
    Wp = _weights(Hp)
    if progress:
        progress(f"moving track: relocating {n_pairs} pole pairs on {pole_positions} positions")
    poles = relocate_poles(s, Hp.reshape(f.size, -1), Wp.reshape(f.size, -1),
                           starting_poles(band_hz[0] * 1.2, band_hz[1] * 0.9, n_pairs), n_iter=n_iter,
                           progress=(lambda i, n: progress(f"  relocation {i}/{n}")) if progress else None)
    res = np.empty((n_pos, poles.size, 6), dtype=complex)
    const = np.empty((n_pos, 6))
    block = 256
    # the static receptance as one more sample, weighted to hold it: a moving wheel's
    # sleeper passing is its variation along the rail, 1-2 % of its level, which a fit
    # good to 0.1 % from 50 Hz up got 15 % wrong
    f_res = np.concatenate([[0.0], f])
    s_res = 2j * np.pi * f_res
    for b0 in range(0, n_pos, block):
        arcs = positions[b0:b0 + block]
        H = exact_receptance(track, arcs, f_res, patch)
        W = _weights(H)
        W[0] *= STATIC_WEIGHT
        for c in range(6):
            # one weight per component for the block (its positions' mean): one
            # factorisation serves them all. Each position weighted by its own curve was
            # measured too: the same errors at 8x the time
            r, d = fit_residues(s_res, H[:, :, c], W[:, :, c].mean(axis=1), poles)
            res[b0:b0 + arcs.size, :, c] = r.T
            const[b0:b0 + arcs.size, c] = d
        if progress:
            progress(f"  residues {min(b0 + block, n_pos)}/{n_pos} positions")
    return MovingTrack(poles, res, const, positions, C, (float(band_hz[0]), float(band_hz[1])))


@dataclass(frozen=True)
class SensorPath:
    """The rail sensor's acceleration (m/s^2) per contact force (N) at a moving source:
    shared poles, residues ``residues[position, pole, 3 * sensor axis + force axis]`` and
    a feedthrough ``constant[position, 9]`` at the source arcs ``positions_m``. The
    source's position weights the input (``z' = p z + R(x(t)) F``, ``a = sum 2 Re z + D F``):
    the receiver stands still, so the form is the modes' own."""

    poles: NDArray[np.complex128]
    residues: NDArray[np.complex128]
    constant: NDArray[np.float64]
    positions_m: NDArray[np.float64]
    circumference_m: float

    def weights(self, arcs_m: NDArray[np.float64]) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
        """Residues (n, poles, 9) and constants (n, 9) at many source arcs, interpolated."""
        x = np.mod(np.asarray(arcs_m, float), self.circumference_m)
        pos = np.append(self.positions_m, self.circumference_m)
        i = np.clip(np.searchsorted(pos, x, side="right") - 1, 0, self.positions_m.size - 1)
        j = (i + 1) % self.positions_m.size
        a = ((x - pos[i]) / (pos[i + 1] - pos[i]))[:, None]
        return ((1 - a)[:, :, None] * self.residues[i] + a[:, :, None] * self.residues[j],
                (1 - a) * self.constant[i] + a * self.constant[j])

    def response(self, arcs_m: NDArray[np.float64], force_n: NDArray[np.float64], dt_s: float,
                 state: tuple[NDArray[np.complex128], NDArray[np.complex128]] | None = None,
                 ) -> tuple[NDArray[np.float64], tuple[NDArray[np.complex128], NDArray[np.complex128]]]:
        """(n, 3) sensor acceleration for one contact's force history (n, 3) at the arcs:
        one first-order-hold recursion per pole over the whole block (scipy.signal.lfilter),
        no feedback into the contact. ``state``: a previous block's end (its last states and
        inputs, (poles, 3) each); None starts at rest under the first force. Returns the
        acceleration and the end state."""
        from scipy.signal import lfilter

        n, npole = len(arcs_m), self.poles.size
        R, D = self.weights(arcs_m)
        u = np.einsum("npsf,nf->nps", R.reshape(n, npole, 3, 3), force_n)  # (n, poles, sensor axes)
        E, G0, G1 = _foh_pole(self.poles, dt_s)
        # z' = p z + u at rest under a constant u is z = -u / p
        z_prev, u_prev = (-u[0] / self.poles[:, None], u[0]) if state is None else state
        z = np.empty_like(u)
        for k in range(npole):
            # z[i] = G1 u[i] + G0 u[i-1] + E z[i-1]: the first step's memory as lfilter's zi
            zi = (G0[k] * u_prev[k] + E[k] * z_prev[k])[None, :]
            z[:, k], _ = lfilter([G1[k], G0[k]], [1.0, -E[k]], u[:, k], axis=0, zi=zi)
        half = np.where(self.poles.imag == 0, 0.5, 1.0)  # a real pole's residue counts once
        acc = 2.0 * np.real(np.einsum("k,nks->ns", half, z)) + np.einsum("nsf,nf->ns", D.reshape(n, 3, 3), force_n)
        return acc, (z[-1], u[-1])


def sensor_transfer(track: ModalTrack, sensor_arc_m: float, arcs_m: NDArray[np.float64],
                    f_hz: NDArray[np.float64], patch: Patch = Patch()) -> NDArray[np.complex128]:
    """(F, n, 9) accelerance (m/s^2 per N) from a contact force at the arcs to the rail
    head over the sensor, every kept mode with its diagonal damping (sensor axis major)."""
    w = 2 * np.pi * np.asarray(f_hz, float)
    inv = -(w[None] ** 2) / (track.omega[:, None] ** 2 - w[None] ** 2
                             + 2j * (track.zeta * track.omega)[:, None] * w[None])
    Ss = track.head_shape(float(sensor_arc_m))
    S = contact_shapes(track, arcs_m, patch)
    out = np.empty((w.size, len(arcs_m), 9), dtype=complex)
    for c in range(9):
        i, j = divmod(c, 3)
        out[:, :, c] = _modal_sum(Ss[i][None, :] * S[:, j, :], inv)
    return out


def fit_sensor_path(track: ModalTrack, sensor_arc_m: float, positions_m: NDArray[np.float64], span_m: float,
                    n_pairs: int = 40, band_hz: tuple[float, float] = (50.0, 12000.0), n_freq: int = 400,
                    near_spans: float = 3.0, patch: Patch = Patch(),
                    progress: Callable[[str], None] | None = None) -> SensorPath:
    """Fit the sensor path: poles relocated on sources within ``near_spans`` spans of the
    sensor (its pass-by window, where its signal is), residues at every source position of
    ``positions_m`` round the ring, each block of positions weighted by its mean level."""
    C = track.circumference_m
    f = np.geomspace(band_hz[0], band_hz[1], n_freq)
    s = 2j * np.pi * f
    near = sensor_arc_m + span_m * np.linspace(-near_spans, near_spans, 25)
    Hn = sensor_transfer(track, sensor_arc_m, near, f, patch)
    # each source by the level of the sensor's response to it, each axis pair relative
    Wn = 1.0 / np.maximum(np.abs(Hn), 1e-3 * np.abs(Hn).max(axis=(0, 1), keepdims=True))
    if progress:
        progress(f"sensor path: relocating {n_pairs} pole pairs on {near.size} sources")
    poles = relocate_poles(s, Hn.reshape(f.size, -1), Wn.reshape(f.size, -1),
                           starting_poles(band_hz[0] * 1.2, band_hz[1] * 0.9, n_pairs))
    n_pos = positions_m.size
    res = np.empty((n_pos, poles.size, 9), dtype=complex)
    const = np.empty((n_pos, 9))
    block = 256
    for b0 in range(0, n_pos, block):
        arcs = positions_m[b0:b0 + block]
        H = sensor_transfer(track, sensor_arc_m, arcs, f, patch)
        for c in range(9):
            w = 1.0 / np.maximum(np.abs(H[:, :, c]).mean(axis=1), 1e-30)
            r, d = fit_residues(s, H[:, :, c], w, poles)
            res[b0:b0 + arcs.size, :, c] = r.T
            const[b0:b0 + arcs.size, c] = d
        if progress:
            progress(f"  sensor residues {min(b0 + block, n_pos)}/{n_pos} positions")
    return SensorPath(poles, res, const, np.asarray(positions_m, float), C)


def moving_track_path(basis: Path, **fit_args) -> Path:
    """Where the fit (with ``fit_args`` of :func:`fit_moving_track`) of the basis cached at
    ``basis`` is cached, beside it."""
    key = json.dumps([_FIT_VERSION, sorted((k, repr(v)) for k, v in fit_args.items())])
    return basis.with_name(basis.stem + f"-moving-{hashlib.sha256(key.encode()).hexdigest()[:10]}.npz")


def cached_moving_track(track: ModalTrack, path: Path | None, **fit_args) -> MovingTrack:
    """:func:`fit_moving_track`, cached at ``path`` (None: not cached)."""
    if path is not None and path.exists():
        try:
            with np.load(path) as z:
                return MovingTrack(z["poles"], z["residues"], z["constant"], z["positions"],
                                   float(z["circumference"]), (float(z["band"][0]), float(z["band"][1])))
        except (OSError, KeyError, ValueError):
            pass
    mt = fit_moving_track(track, **fit_args)
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.stem + ".tmp.npz")
            np.savez(tmp, poles=mt.poles, residues=mt.residues, constant=mt.constant, positions=mt.positions_m,
                     circumference=mt.circumference_m, band=np.array(mt.band_hz))
            tmp.replace(path)
        except OSError:
            pass
    return mt


# --- moving loads, for checks: the linear track under a force that moves along the rail ---

def _foh_pole(p: NDArray[np.complex128], dt: float) -> tuple[NDArray, NDArray, NDArray]:
    """Exact first-order hold of z' = p z + f: z+ = E z + G0 f + G1 f+."""
    E = np.exp(p * dt)
    g = (E - 1.0) / p
    G1 = (E - 1.0 - p * dt) / (p**2 * dt)
    return E, g - G1, G1


def moving_load_fitted(mt: MovingTrack, arcs_m: NDArray[np.float64], force_n: NDArray[np.float64],
                       dt_s: float) -> NDArray[np.float64]:
    """(n, 3) rail-head displacement (m) at the moving contact under ``force_n`` (n, 3)
    applied there, by the moving-frame form; starts at rest under the first force."""
    p = mt.poles
    E, G0, G1 = _foh_pole(p, dt_s)
    # a real pole's residue counts once: 2 Re(r z) / 2
    half = np.where(p.imag == 0, 0.5, 1.0)[:, None]
    z = -force_n[0][None, :] / p[:, None]
    out = np.empty((len(arcs_m), 3))
    for i, a in enumerate(arcs_m):
        if i:
            z = E[:, None] * z + G0[:, None] * force_n[i - 1][None] + G1[:, None] * force_n[i][None]
        r, d = mt.at(float(a))
        R = unpack(r * half)  # (poles, 3, 3)
        out[i] = 2.0 * np.real(np.einsum("kij,kj->i", R, z)) + unpack(d) @ force_n[i]
    return out


def moving_load_exact(track: ModalTrack, arcs_m: NDArray[np.float64], force_n: NDArray[np.float64],
                      dt_s: float, patch: Patch = Patch(), sensor_arc_m: float | None = None):
    """The same with every kept mode, its input and output shape at the contact's present
    position (the exact rolling kernel's track, first-order hold per mode). With
    ``sensor_arc_m``: also the rail head's acceleration there, (displacement, acceleration)."""
    p11, p12, p21, p22, b0q, b0v, b1q, b1v = modal_foh(track.omega, track.zeta, dt_s)
    shapes = _PatchShapes(track, patch)
    S = shapes.at(arcs_m[0])
    fm_prev = S.T @ force_n[0]
    q = fm_prev / track.omega**2
    qd = np.zeros_like(q)
    out = np.empty((len(arcs_m), 3))
    out[0] = S @ q
    Ss = track.head_shape(float(sensor_arc_m)) if sensor_arc_m is not None else None
    acc = np.zeros((len(arcs_m), 3))
    two_zw, w2 = 2.0 * track.zeta * track.omega, track.omega**2
    for i in range(1, len(arcs_m)):
        S = shapes.at(arcs_m[i])
        fm = S.T @ force_n[i]
        q, qd = (p11 * q + p12 * qd + b0q * fm_prev + b1q * fm, p21 * q + p22 * qd + b0v * fm_prev + b1v * fm)
        fm_prev = fm
        out[i] = S @ q
        if Ss is not None:
            acc[i] = Ss @ (fm - two_zw * qd - w2 * q)
    return (out, acc) if Ss is not None else out


__all__ = ["MovingTrack", "PAIRS", "Patch", "SensorPath", "fit_sensor_path", "sensor_transfer", "cached_moving_track", "exact_receptance", "fit_moving_track",
           "moving_load_exact", "moving_load_fitted", "moving_track_path", "unpack"]
