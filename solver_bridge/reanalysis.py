"""Modal reanalysis: the reduced track after a change of its pads or fastenings,
without a new eigen-solution of the full model.

A change of resilient parts (stiffer pads, a clip removed, a frequency-dependent
railpad) touches only the DOFs those parts connect. In the kept modes' coordinates the
changed system is ``K = diag(omega^2) + Phi_R^T dK Phi_R`` (mass unchanged, shapes mass-
normalised), with ``Phi_R`` the basis rows at those DOFs (stored with the basis). Its
eigenvectors ``V`` mix the old modes into the new ones: new shapes ``Phi V``. This is
the Rayleigh-Ritz solution in the old basis - exact for changes the basis spans, and a
stiff-side approximation otherwise (a local softening is captured as far as the kept
modes up to ``modal_fmax_hz`` can bend). Damping follows the baseline's diagonal
convention: ``diag(V^T (diag(2 zeta omega) + Phi_R^T dC Phi_R) V)``.

Cost with ~1500 modes: one dense symmetric eigenproblem and one product of the rail
shapes (about 2 s), against ~100 s for a new basis.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray

from solver_bridge.track_modal import ModalTrack
from solver_bridge.track_model import TrackModel


def modal_part(track: ModalTrack, matrix: sp.spmatrix) -> NDArray[np.float64]:
    """``Phi_R^T A Phi_R`` for a sparse matrix ``A`` over the full model's DOFs that is
    non-zero only at the resilient DOFs (n_modes x n_modes). A change at a few sleepers
    (a clip lost, a pad hanging) is projected through its own rows alone - the same
    product, without the ~6000 rows of zeros (1 s -> 0.03 s at ~1400 modes)."""
    if track.resilient_dofs is None or track.resilient_shapes is None:
        raise ValueError("this modal basis has no resilient-DOF rows (an old cache entry?)")
    R = track.resilient_dofs
    coo = sp.coo_matrix(matrix)
    if not np.isin(coo.row[coo.data != 0], R).all():
        raise ValueError("the change touches DOFs outside the pads and fastenings")
    A = sp.csr_matrix(matrix)[R][:, R]
    A.eliminate_zeros()
    P = track.resilient_shapes
    touched = np.unique(np.concatenate([A.indices, np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))]))
    if touched.size < A.shape[0] // 2:  # a local change (one sleeper's pad or clip): its rows alone
        Pt = P[touched]
        return Pt.T @ (A[touched][:, touched] @ Pt)
    return P.T @ (A @ P)


def parts_modal(track: ModalTrack, model: TrackModel, matrix: str, parts: tuple[str, ...]) -> NDArray[np.float64]:
    """:func:`modal_part` of the sum of the model's ``parts`` of one ``matrix`` ("K" or
    "C"), kept on the model per reduced track: an effect's knots all project the same
    pads or fastenings (about 1 s each at ~1400 modes). One track per key: a projection
    onto another basis replaces it (a reduced track is ~100 MB; only the base one recurs)."""
    key = ("parts_modal", matrix, parts)
    hit = model._cache.get(key)
    if hit is not None and hit[0] is track:
        return hit[1]
    mats = model.K if matrix == "K" else model.C
    out = modal_part(track, sum(mats[p] for p in parts))
    model._cache[key] = (track, out)
    return out


def reanalyse(track: ModalTrack, dk_modal: NDArray[np.float64] | None = None,
              dc_modal: NDArray[np.float64] | None = None, resilient: bool = True) -> ModalTrack:
    """The reduced track with modal stiffness and damping increments (n x n, symmetric).
    ``resilient=False``: without the rows at the resilient DOFs (a track only run, never
    re-analysed again: their product is ~1 s of the ~3 s)."""
    n = track.n_modes
    w = track.omega
    k = np.diag(w**2)
    if dk_modal is not None:
        k = k + 0.5 * (dk_modal + dk_modal.T)
    lam, V = sla.eigh(k, check_finite=False)
    if lam[0] <= 0:
        raise ValueError(f"the changed track is unstable (lowest eigenvalue {lam[0]:.3g})")
    omega = np.sqrt(lam)
    c = 2.0 * track.zeta * w
    if dc_modal is not None:
        cm = np.diag(c) + 0.5 * (dc_modal + dc_modal.T)
        cdiag = np.einsum("ij,ik,kj->j", V, cm, V, optimize=True)
    else:
        cdiag = np.einsum("ij,i,ij->j", V, c, V)
    zeta = np.maximum(cdiag, 0.0) / (2.0 * omega)
    rs = track.rail_shapes
    rail = np.ascontiguousarray((rs.reshape(-1, n) @ V).reshape(rs.shape))
    res = None if track.resilient_shapes is None or not resilient else \
        np.ascontiguousarray(track.resilient_shapes @ V)
    return dataclasses.replace(track, omega=omega, zeta=zeta, rail_shapes=rail, resilient_shapes=res,
                               resilient_dofs=track.resilient_dofs if resilient else None,
                               damping_matrix=None)


def frequency_scaled(part_modal: NDArray[np.float64], scale: NDArray[np.float64]) -> NDArray[np.float64]:
    """Increment of a part whose value is multiplied by ``scale[j]`` when evaluated at
    mode j's own frequency (a frequency-dependent element in modal synthesis): the
    symmetric ``(S A + A S) / 2`` with ``S = diag(scale - 1)``."""
    s = np.asarray(scale, float) - 1.0
    return 0.5 * (s[:, None] * part_modal + part_modal * s[None, :])
