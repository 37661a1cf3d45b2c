"""Lumped high-frequency track modes: a few states per contact instead of a thousand.

Above a split frequency the ring's modes overlap heavily (about 170 modes per kHz,
half-power bandwidths of 2 zeta f, 100-600 Hz): at one rail point their sum is a smooth
function of frequency. Modes of one frequency band (relative width ``rel_width``) and
one damping class are lumped into a *cluster* j with one frequency and damping; at a
rail-head point s the cluster's residue R_j(s) = sum_m phi_m(s) phi_m(s)^T (3 x 3) is
what the contact sees, factorised R_j = L_j L_j^T (the symmetric square root, smooth in s). Each
cluster becomes three unit-mass oscillators per wheel whose "mode shapes" at the
contact are the columns of L_j(s): a moving-load system of the same form as the exact
modal one, so it is passive, has the same energy bookkeeping, and reproduces the point
receptance at every position of the span (sleeper passing, pinned-pinned) while the
wheel moves a few millimetres over the memory of these modes.

The rail sensor sees a wheel's lumped states through the cluster transfer T_j(s) =
sum_m phi_m(sensor) phi_m(s)^T: its reading is sum_j M_j(s) x_j'' with M_j = T_j
L_j^-T. Near the wheel this is within about 1.5 dB of the exact modes in every band;
metres away, where the level is 10-20 dB lower, the lumping loses the propagation delay
and the bands are only right to a few dB.

What the lumping drops: the coupling of the two wheels through modes above the split
(half a ring apart; the global, exact modes below the split carry it). Rail joints: one
set of lumped states treats the rail on both sides of a joint as one (L(s) L(s')^T for
s, s' a patch apart), while across the rig's joints a cluster's coherence
(:func:`joint_coherence`) goes from about 0.9 near 1 kHz through 0 (most clusters above
2 kHz) to -0.75; with one set the wheel crossing a joint excited the modes far too
little (Fz 2-5 kHz 8-9 dB low, all of it at the joints: with the joints welded the
lumping is within 0.5 dB of the exact modes up to 5 kHz), with independent sets per
side too much (+2 to +5 dB). So each wheel has three banks: a shared one and each
side's own; within ``JOINT_RAMP_M`` of a joint the receptance is split between them so
that two points across the joint keep the cluster's coherence and every point its whole
point receptance (kernel: ``_lumped_raw``, ``_lumped_knot``). A side's own bank that
the patch leaves is frozen and, when the wheel reaches that side's rail again, dropped
(its energy booked as dissipated). The coherence is fitted per oscillator, so per
direction (:func:`joint_coherence`). Measured (4 s nominal run, lumped minus exact, in
0.1-0.6 / 0.6-2 / 2-5 / 5-10 kHz): Fz and Fy within 0.8 dB, wheel accelerations within
1.0 dB, Fx +0.4 / +2.7 / -0.2 / +0.2 dB. The Fx excess is the joint impact itself
(500-1100 Hz, within 10 mm of a joint, 50 % more than the exact modes; elsewhere
within 1.2 dB) and goes with a split at 2 kHz (every force band within 1.1 dB). The
rail sensor is 2-7 dB off above 3 kHz: 96-99 % of its energy there arrives while a
wheel crosses the joints 1.56 m either side of sleeper 75, a path over which a
cluster of one frequency cannot carry the propagation delay.

Tables of L (``shapes``) and M (``sensor``) are tabulated every ``pitch_m`` round the
ring and interpolated linearly (the shapes vary over a wavelength, 0.1 m and more).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver_bridge.modes import cache_dir
from solver_bridge.track_modal import ModalTrack, head_weights

_LUMP_VERSION = "lump-2"


@dataclass(frozen=True)
class LumpedTrack:
    """The split of a :class:`ModalTrack`: exact modes below ``split_hz`` (indices into
    the track's modes), and the lumped oscillators above it (shared by both wheels,
    each wheel has its own states)."""

    split_hz: float
    low: NDArray[np.int64]  # exact modes kept (indices into the track's modes)
    omega: NDArray[np.float64]  # (P,) rad/s of each lumped oscillator
    zeta: NDArray[np.float64]  # (P,)
    shapes: NDArray[np.float64]  # (n_tab, 3, P) contact "shapes" (columns of L_j) at s = i * pitch
    sensor: NDArray[np.float64]  # (n_tab, 3, P) rail-sensor readout M_j at the wheel's arc s
    pitch_m: float
    sensor_arc_m: float
    n_lumped_modes: int  # exact modes replaced

    @property
    def n_pseudo(self) -> int:
        return int(self.omega.size)

    def at(self, table: NDArray[np.float64], arc_m: float, circumference_m: float) -> NDArray[np.float64]:
        """Linear interpolation of a table at an arc position (3, P)."""
        n = table.shape[0]
        x = (arc_m % circumference_m) / self.pitch_m
        i = int(np.floor(x))
        a = x - i
        return (1 - a) * table[i % n] + a * table[(i + 1) % n]


def head_shapes_at(track: ModalTrack, arcs_m: NDArray[np.float64], modes: NDArray[np.int64]) -> NDArray[np.float64]:
    """(n, 3, len(modes)) rail-head shapes of the chosen modes at many arc positions."""
    C = track.circumference_m
    s = np.mod(np.asarray(arcs_m, float), C)
    e = np.clip(np.searchsorted(track.elem_start_m, s, side="right") - 1, 0, track.elem_start_m.size - 1)
    xi = np.clip((s - track.elem_start_m[e]) / track.elem_length_m[e], 0.0, 1.0)
    out = np.empty((s.size, 3, modes.size))
    rows = track.rail_shapes[:, :, modes]  # (nodes, 6, nm)
    for i in range(s.size):
        w = head_weights(float(xi[i]), float(track.elem_length_m[e[i]]), track.head_height_m)
        a, b = track.elem_nodes[e[i]]
        out[i] = w[:, :6] @ rows[a] + w[:, 6:] @ rows[b]
    return out


def clusters(track: ModalTrack, split_hz: float, rel_width: float, n_damping: int) -> list[NDArray[np.int64]]:
    """Modes above the split grouped by frequency band (log width ``rel_width``) and
    damping class (``n_damping`` quantile classes of log zeta)."""
    f = track.omega / (2 * np.pi)
    hi = np.flatnonzero(f >= split_hz)
    if hi.size == 0:
        return []
    band = np.floor(np.log(f[hi] / split_hz) / rel_width).astype(np.int64)
    lz = np.log(track.zeta[hi])
    if n_damping > 1:
        cuts = np.quantile(lz, np.linspace(0, 1, n_damping + 1)[1:-1])
        cls = np.digitize(lz, cuts)
    else:
        cls = np.zeros(hi.size, np.int64)
    key = band * n_damping + cls
    return [hi[key == k] for k in np.unique(key)]


def _sqrt_psd(R: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Symmetric square roots L of a stack of 3 x 3 residues, and their inverses; R is
    regularised by 1e-6 of its trace. The symmetric root is the one factor that is a
    smooth function of R alone (a Cholesky factor's columns swing where a diagonal entry
    is small, and a moving wheel reads that swing as a spurious excitation)."""
    R = R + (1e-6 * np.trace(R, axis1=1, axis2=2) + 1e-300)[:, None, None] * np.eye(3)
    lam, V = np.linalg.eigh(R)
    root = np.sqrt(lam)
    return np.einsum("nij,nj,nkj->nik", V, root, V), np.einsum("nij,nj,nkj->nik", V, 1.0 / root, V)


def lumped_track(track: ModalTrack, split_hz: float, sensor_arc_m: float, rel_width: float = 0.1,
                 n_damping: int = 3, pitch_m: float = 1e-3, use_cache: bool = True) -> LumpedTrack:
    """Build (or load from the cache) the lumped split of ``track``."""
    key = json.dumps([_LUMP_VERSION, track.omega.size, float(track.omega.sum()), float(np.abs(track.rail_shapes).sum()),
                      float(track.zeta.sum()), split_hz, sensor_arc_m, rel_width, n_damping, pitch_m])
    path = cache_dir() / f"lump-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npz"
    f = track.omega / (2 * np.pi)
    low = np.flatnonzero(f < split_hz)
    if use_cache and path.exists():
        try:
            with np.load(path) as z:
                return LumpedTrack(split_hz, low, z["omega"], z["zeta"], z["shapes"], z["sensor"], pitch_m, sensor_arc_m,
                                   int(z["n_lumped"]))
        except (OSError, KeyError, ValueError):
            pass
    groups = clusters(track, split_hz, rel_width, n_damping)
    C = track.circumference_m
    n_tab = int(round(C / pitch_m))
    pitch = C / n_tab  # a whole number of table steps round the ring
    arcs = np.arange(n_tab) * pitch
    hi = np.concatenate(groups) if groups else np.zeros(0, np.int64)
    # weights of each mode for the cluster's frequency and damping: its mean squared head
    # amplitude round the ring (what it contributes to the point receptance)
    probe = head_shapes_at(track, np.linspace(0, C, 256, endpoint=False), hi)
    weight = dict(zip(hi.tolist(), np.sum(probe**2, axis=(0, 1)).tolist()))
    P = 3 * len(groups)
    omega = np.empty(P)
    zeta = np.empty(P)
    for j, g in enumerate(groups):
        w = np.array([weight[m] for m in g.tolist()])
        # frequency that keeps the cluster's static compliance, damping weighted alike
        om = 1.0 / np.sqrt(np.sum(w / track.omega[g] ** 2) / np.sum(w))
        omega[3 * j:3 * j + 3] = om
        zeta[3 * j:3 * j + 3] = np.sum(w * track.zeta[g]) / np.sum(w)
    shapes = np.empty((n_tab, 3, P))
    sensor = np.empty((n_tab, 3, P))
    sens = head_shapes_at(track, np.array([sensor_arc_m]), hi)[0]  # (3, n_hi)
    pos = {m: i for i, m in enumerate(hi.tolist())}
    cols = [np.array([pos[m] for m in g.tolist()]) for g in groups]
    chunk = 512
    for c0 in range(0, n_tab, chunk):
        S = head_shapes_at(track, arcs[c0:c0 + chunk], hi)  # (n, 3, n_hi)
        for j, cj in enumerate(cols):
            Sj = S[:, :, cj]
            L, Linv = _sqrt_psd(np.einsum("nim,njm->nij", Sj, Sj))
            T = np.einsum("im,njm->nij", sens[:, cj], Sj)  # sensor direction x force direction
            M = T @ Linv  # M = T L^-T, L symmetric
            shapes[c0:c0 + chunk, :, 3 * j:3 * j + 3] = L
            sensor[c0:c0 + chunk, :, 3 * j:3 * j + 3] = M
    out = LumpedTrack(split_hz, low, omega, zeta, np.ascontiguousarray(shapes), np.ascontiguousarray(sensor), pitch,
                      sensor_arc_m, int(hi.size))
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.stem + ".tmp.npz")
            np.savez(tmp, omega=omega, zeta=zeta, shapes=out.shapes, sensor=out.sensor, n_lumped=hi.size)
            tmp.replace(path)
        except OSError:
            pass
    return out


def joint_coherence(track: ModalTrack, split_hz: float, joint_arcs_m: NDArray[np.float64], rel_width: float = 0.1,
                    n_damping: int = 3, gap_m: float = 5e-4) -> NDArray[np.float64]:
    """(P,) each lumped oscillator's coherence r across the rail joints.

    With a and b the rail heads ``gap_m`` either side of a joint, the exact cross-residue
    of a cluster is R(a, b) = sum_m phi_m(a) phi_m(b)^T, the lumped one
    sum_d r_d L_d(a) L_d(b)^T (L_d: column d of the cluster's factor, one oscillator;
    only the shared bank reaches across). The three r_d are the least-squares fit of
    the nine entries, each scaled by its point residues sqrt(R_ii(a) R_jj(b)) so that
    every direction counts (the fit is over all the joints), clipped to [-1, 1].

    Per oscillator, not per cluster: the longitudinal coherence is not the vertical
    one (near 1 kHz z 1.0 with x -0.2, at 1.3 kHz z 0.7 with x -0.4), and a cluster's
    one coherence, the trace ratio, is that of its largest direction (mostly lateral):
    with it Fz 5-10 kHz came out 1.0 dB and Fx 1.8 dB above the exact modes, with
    these 0.1 and 0.2 dB. One on a continuous rail."""
    groups = clusters(track, split_hz, rel_width, n_damping)
    out = np.ones(3 * len(groups))
    J = np.asarray(joint_arcs_m, float)
    if J.size == 0:
        return out
    for j, g in enumerate(groups):
        A = head_shapes_at(track, J - gap_m, g)  # (joints, 3, modes of the cluster)
        B = head_shapes_at(track, J + gap_m, g)
        Ra = np.einsum("nim,njm->nij", A, A)
        Rb = np.einsum("nim,njm->nij", B, B)
        scale = 1.0 / np.sqrt(np.einsum("nii->ni", Ra)[:, :, None] * np.einsum("nii->ni", Rb)[:, None, :] + 1e-300)
        target = np.einsum("nim,njm->nij", A, B) * scale
        La = _sqrt_psd(Ra)[0]
        Lb = _sqrt_psd(Rb)[0]
        basis = np.einsum("nid,njd->nijd", La, Lb) * scale[..., None]  # (joints, 3, 3, oscillator)
        r, *_ = np.linalg.lstsq(basis.reshape(-1, 3), target.reshape(-1), rcond=None)
        out[3 * j:3 * j + 3] = np.clip(r, -1.0, 1.0)
    return out


def lumped_receptance(lt: LumpedTrack, arc_a: float, arc_b: float, circumference_m: float,
                      f_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
    """(n_f, 3, 3) receptance of the lumped part between two contact positions (the
    moving-load form L(a) h L(b)^T)."""
    La = lt.at(lt.shapes, arc_a, circumference_m)
    Lb = lt.at(lt.shapes, arc_b, circumference_m)
    w = 2 * np.pi * np.asarray(f_hz, float)[:, None]
    h = 1.0 / (lt.omega**2 - w**2 + 2j * lt.zeta * lt.omega * w)
    return np.einsum("ip,fp,jp->fij", La, h, Lb)


def lumped_sensor_transfer(lt: LumpedTrack, arc_m: float, circumference_m: float,
                           f_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
    """(n_f, 3, 3) receptance from a contact force at ``arc_m`` to the rail sensor
    through the lumped states (M h L^T)."""
    L = lt.at(lt.shapes, arc_m, circumference_m)
    M = lt.at(lt.sensor, arc_m, circumference_m)
    w = 2 * np.pi * np.asarray(f_hz, float)[:, None]
    h = 1.0 / (lt.omega**2 - w**2 + 2j * lt.zeta * lt.omega * w)
    return np.einsum("ip,fp,jp->fij", M, h, L)

