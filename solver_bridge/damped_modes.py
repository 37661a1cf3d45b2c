"""Damped (complex) modes of the reduced track: the non-proportional damping kept.

The pads, fastenings and joints damp the track at discrete points, so the modal damping
matrix is far from diagonal: between 300 Hz and 3 kHz the kept modes have damping
ratios near 0.1 and lie a few Hz apart, and the diagonal alone (what
:func:`solver_bridge.track_modal.modal_receptance` uses) puts the point receptance at the
rail head up to 6 dB off the direct solve. Here the kept modes' state-space system

    d/dt [q, q'] = [[0, I], [-diag(omega^2), -D]] [q, q'] + [0, Phi^T F]

(``D`` the basis's whole damping matrix) is diagonalised once: poles ``lambda_k`` and
residue-normalised shapes ``psi_k`` with

    H(s) = sum_k psi_k psi_k^T / (s - lambda_k)   over every pole (conjugates included),

which is exact for the kept modes. Together with the residual static flexibility of the
modes above ``modal_fmax_hz`` (stored with the basis) this is the track the rolling model
is to carry; :func:`damped_point_receptance` evaluates it at rail points for the check
against the direct solve (bench/modal_track.py, tests/test_damped_modes.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from solver_bridge.beam import rigid_offset
from solver_bridge.track_modal import RESIDUAL_BAND, ModalTrack, head_node_order, node_point_shape


@dataclass(frozen=True)
class DampedModes:
    """Poles (rad/s; one of each complex-conjugate pair, Im > 0, and every real pole of
    an overdamped motion) and their residue-normalised modal-coordinate vectors
    ``vectors[:, k]`` (n_modes,): the track's rail shapes of pole k are
    ``track.rail_shapes @ vectors[:, k]``."""

    poles: NDArray[np.complex128]
    vectors: NDArray[np.complex128]

    @property
    def conjugated(self) -> NDArray[np.bool_]:
        """Poles that stand for a pair (their conjugate is not listed)."""
        return self.poles.imag > 0.0


def damped_modes(track: ModalTrack) -> DampedModes:
    """The kept modes' damped modes from the basis's damping matrix (the diagonal, i.e.
    2 zeta omega, where the track carries none)."""
    n = track.n_modes
    D = track.damping_matrix if track.damping_matrix is not None else np.diag(2.0 * track.zeta * track.omega)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -np.diag(track.omega**2)
    A[n:, n:] = -D
    lam, V = sla.eig(A, check_finite=False)
    keep = lam.imag >= 0.0  # real poles have exactly zero imaginary part (real input matrix)
    lam, psi = lam[keep], V[:n, keep]
    # for symmetric M = I, D, K: the residue of pole k is psi psi^T / (psi^T (2 lambda I + D) psi)
    a = np.einsum("ik,ik->k", psi, 2.0 * lam[None, :] * psi + D @ psi)
    return DampedModes(lam, psi / np.sqrt(a)[None, :])


def damped_receptance(dm: DampedModes, shape_a: NDArray[np.float64], shape_b: NDArray[np.float64],
                      f_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
    """Receptance (m/N) between two real modal shape rows (n_modes,) of the kept modes,
    their damping coupled."""
    pa = shape_a @ dm.vectors
    pb = shape_b @ dm.vectors
    s = 2j * np.pi * np.asarray(f_hz, float)[:, None]
    r = pa * pb
    pair = dm.conjugated
    return np.sum(r / (s - dm.poles) + np.where(pair, np.conj(r), 0.0) / (s - np.conj(dm.poles)), axis=1)


def residual_receptance(track: ModalTrack, node_a: int, offset_a: NDArray[np.float64], dir_a: NDArray[np.float64],
                        node_b: int, offset_b: NDArray[np.float64], dir_b: NDArray[np.float64]) -> float:
    """Static flexibility (m/N) of the modes above the basis's top between two points
    rigidly offset from head nodes at most RESIDUAL_BAND nodes apart (0 further apart,
    where it is negligible)."""
    if track.residual is None:
        return 0.0
    order = head_node_order(track.rail_arc_m, track.rail_shapes.shape[0])
    pa = int(np.flatnonzero(order == node_a)[0])
    pb = int(np.flatnonzero(order == node_b)[0])
    n = order.size
    j = (pb - pa + n // 2) % n - n // 2
    if abs(j) > RESIDUAL_BAND:
        return 0.0
    ta = np.asarray(dir_a, float) @ rigid_offset(np.asarray(offset_a, float))
    tb = np.asarray(dir_b, float) @ rigid_offset(np.asarray(offset_b, float))
    return float(ta @ track.residual[pa, RESIDUAL_BAND + j] @ tb)


def damped_point_receptance(track: ModalTrack, dm: DampedModes, node_a: int, offset_a: NDArray[np.float64],
                            dir_a: NDArray[np.float64], node_b: int, offset_b: NDArray[np.float64],
                            dir_b: NDArray[np.float64], f_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
    """Receptance (m/N) between two rail points (rigid offsets from head nodes, unit
    directions): the damped kept modes plus the left-out modes' static flexibility."""
    sa = np.asarray(dir_a, float) @ node_point_shape(track, node_a, offset_a)
    sb = np.asarray(dir_b, float) @ node_point_shape(track, node_b, offset_b)
    return damped_receptance(dm, sa, sb, f_hz) + residual_receptance(track, node_a, offset_a, dir_a, node_b, offset_b,
                                                                      dir_b)


@dataclass(frozen=True)
class RealForm:
    """The damped modes as real first-order blocks, the form a time-stepping kernel
    carries with real shape columns.

    A complex pair lambda = sigma + i omega with vector psi = p + i r becomes two
    columns P = sqrt2 p, R = sqrt2 r and states X = sqrt2 Re z, Y = -sqrt2 Im z:

        X' = sigma X + omega Y + P.f,   Y' = -omega X + sigma Y - R.f,   q = P X + R Y

    (f the modal force vector, q the kept modes' coordinates). A real pole is one column
    with X' = lambda X + sign P.f, q = P X (sign -1 where its residue is negative).
    ``columns[:, j]`` are modal-coordinate vectors (rail shapes: ``rail_shapes @ columns``);
    ``pair_start`` the first column of each pair (its R is the next column); ``real_cols``
    the single columns with their ``real_pole`` and ``real_sign``."""

    columns: NDArray[np.float64]
    pair_start: NDArray[np.int64]
    sigma: NDArray[np.float64]
    omega_d: NDArray[np.float64]
    real_cols: NDArray[np.int64]
    real_pole: NDArray[np.float64]
    real_sign: NDArray[np.float64]

    def receptance(self, shape_a: NDArray[np.float64], shape_b: NDArray[np.float64],
                   f_hz: NDArray[np.float64]) -> NDArray[np.complex128]:
        """Receptance (m/N) between two real modal shape rows through the real blocks."""
        a = shape_a @ self.columns
        b = shape_b @ self.columns
        s = 2j * np.pi * np.asarray(f_hz, float)[:, None]
        i, j = self.pair_start, self.pair_start + 1
        sg, om = self.sigma, self.omega_d
        # [X, Y] = (sI - A)^-1 [b_P, -b_R], A = [[sg, om], [-om, sg]]
        det = (s - sg) ** 2 + om**2
        x = ((s - sg) * b[i] - om * b[j]) / det
        y = (-om * b[i] - (s - sg) * b[j]) / det
        h = np.sum(a[i] * x + a[j] * y, axis=1)
        k = self.real_cols
        return h + np.sum(self.real_sign * a[k] * b[k] / (s - self.real_pole), axis=1)


def real_form(dm: DampedModes) -> RealForm:
    """The real first-order blocks of the damped modes (:class:`RealForm`)."""
    pair = dm.conjugated
    vp = dm.vectors[:, pair]
    n_pairs = vp.shape[1]
    vr = dm.vectors[:, ~pair]
    # a real pole's vector is real or purely imaginary (its residue's sign)
    re_part = np.abs(vr.real).sum(axis=0) >= np.abs(vr.imag).sum(axis=0)
    rho = np.where(re_part[None, :], vr.real, vr.imag)
    cols = np.empty((dm.vectors.shape[0], 2 * n_pairs + rho.shape[1]))
    cols[:, 0:2 * n_pairs:2] = np.sqrt(2.0) * vp.real
    cols[:, 1:2 * n_pairs:2] = np.sqrt(2.0) * vp.imag
    cols[:, 2 * n_pairs:] = rho
    lam = dm.poles[pair]
    return RealForm(cols, np.arange(0, 2 * n_pairs, 2), lam.real.copy(), lam.imag.copy(),
                    np.arange(2 * n_pairs, cols.shape[1]), dm.poles[~pair].real.copy(),
                    np.where(re_part, 1.0, -1.0))


def damped_cache_path(basis: Path) -> Path:
    """Where the damped modes of the basis cached at ``basis`` are cached."""
    return basis.with_name(basis.stem + "-damped.npz")


def cached_real_form(track: ModalTrack, path: Path | None) -> RealForm:
    """:func:`real_form` of :func:`damped_modes`, cached at ``path`` (beside the basis it
    belongs to; None: not cached) - the eigen-solve of the 2 n state matrix takes tens of
    seconds and depends on nothing else."""
    if path is not None and path.exists():
        try:
            with np.load(path) as z:
                return RealForm(z["columns"], z["pair_start"], z["sigma"], z["omega_d"], z["real_cols"],
                                z["real_pole"], z["real_sign"])
        except (OSError, KeyError, ValueError):
            pass
    rf = real_form(damped_modes(track))
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.stem + ".tmp.npz")
            np.savez(tmp, columns=rf.columns, pair_start=rf.pair_start, sigma=rf.sigma, omega_d=rf.omega_d,
                     real_cols=rf.real_cols, real_pole=rf.real_pole, real_sign=rf.real_sign)
            tmp.replace(path)
        except OSError:
            pass
    return rf


def kernel_columns(rf: RealForm) -> NDArray[np.float64]:
    """The real form's columns in the rolling kernel's order (solver_bridge.damped_kernel):
    every pair's P, then every pair's R (pair b: columns b and n_pairs + b), then the
    real poles' (n_modes, 2 n_pairs + n_real)."""
    return np.ascontiguousarray(np.hstack([rf.columns[:, rf.pair_start], rf.columns[:, rf.pair_start + 1],
                                           rf.columns[:, rf.real_cols]]))
