"""Vector fitting: rational approximations whose poles many frequency responses share.

    H_r(s) ~ sum_n R_rn / (s - p_n) + d_r,   s = j omega,

the poles p_n (stable; complex ones in conjugate pairs, so each response is real in the
time domain) common to every response r, the residues R_rn and the constant d_r its own.
Poles come from Gustavsen and Semlyen's pole relocation (1999) in its relaxed form
(Gustavsen 2006), every response's equations reduced by a QR factorisation to the rows
that hold the shared unknowns (Deschrijver et al. 2008); residues from a weighted linear
least-squares fit with the poles fixed.

Why not scikit-rf's ``VectorFitting``: it fits the N x N parameters of one network; here
thousands of responses (a moving contact's receptance along the ring, each component at
each position) share the poles, each weighted by its own level so that a small component
is fitted to the same relative accuracy as a large one.

Poles are passed and returned as one complex array: an entry with a positive imaginary
part stands for the pair (p, p*), a real entry for one real pole. Residues of a pair are
the complex residue at p (the one at p* its conjugate), of a real pole a real number.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

CArray = NDArray[np.complex128]
FArray = NDArray[np.float64]


def starting_poles(fmin_hz: float, fmax_hz: float, n_pairs: int, damping_ratio: float = 0.01) -> CArray:
    """Lightly damped pairs spaced logarithmically over the band (the usual start)."""
    w = 2 * np.pi * np.geomspace(fmin_hz, fmax_hz, n_pairs)
    return -damping_ratio * w + 1j * w


def n_columns(poles: CArray) -> int:
    """Real unknowns the poles carry: two per pair, one per real pole."""
    return int(sum(1 if p.imag == 0 else 2 for p in poles))


def basis(s: CArray, poles: CArray) -> CArray:
    """(K, N) partial fractions with real coefficients: 1 / (s - a) for a real pole, and
    for a pair 1 / (s - p) + 1 / (s - p*) and j / (s - p) - j / (s - p*), so that
    c1, c2 stand for the residue c1 + j c2 at p."""
    cols = []
    for p in poles:
        if p.imag == 0:
            cols.append(1.0 / (s - p.real))
        else:
            a, b = 1.0 / (s - p), 1.0 / (s - np.conj(p))
            cols.append(a + b)
            cols.append(1j * (a - b))
    return np.array(cols).T


def _stacked(A: NDArray) -> NDArray:
    """Real and imaginary parts stacked along the frequency axis (a vector's only axis,
    else axis -2)."""
    return np.concatenate([A.real, A.imag], axis=-2 if A.ndim > 1 else 0)


def _state_form(poles: CArray) -> tuple[FArray, FArray]:
    """Real state matrix and input vector whose transfer function has these poles and the
    basis's partial fractions as states (Gustavsen's real form)."""
    n = n_columns(poles)
    A = np.zeros((n, n))
    b = np.zeros(n)
    i = 0
    for p in poles:
        if p.imag == 0:
            A[i, i] = p.real
            b[i] = 1.0
            i += 1
        else:
            A[i:i + 2, i:i + 2] = [[p.real, p.imag], [-p.imag, p.real]]
            b[i] = 2.0
            i += 2
    return A, b


def _sorted_poles(z: CArray) -> CArray:
    """Eigenvalues as the module's pole array: stable (an unstable one is reflected),
    one entry per pair (the upper one), real poles after the pairs."""
    z = np.where(z.real > 0, -np.conj(z), z)
    tol = 1e-9 * np.abs(z)
    pairs = z[z.imag > tol]
    reals = z[np.abs(z.imag) <= tol].real.astype(complex)
    return np.concatenate([pairs[np.argsort(pairs.imag)], np.sort(reals)])


def relocate_poles(
    s: CArray,
    H: CArray,
    weight: FArray,
    poles: CArray,
    n_iter: int = 8,
    chunk: int = 64,
    progress: Callable[[int, int], None] | None = None,
) -> CArray:
    """Relocated poles for the responses ``H`` (K, R) at ``s`` (K,) with per-sample
    weights ``weight`` (K, R): ``n_iter`` rounds of relaxed pole relocation from
    ``poles``."""
    K, R = H.shape
    for it in range(n_iter):
        phi = basis(s, poles)
        N = phi.shape[1]
        A1 = np.hstack([phi, np.ones((K, 1))])
        blocks = []
        for r0 in range(0, R, chunk):
            h = H[:, r0:r0 + chunk].T[:, :, None]  # (c, K, 1)
            w = weight[:, r0:r0 + chunk].T[:, :, None]
            A = np.concatenate([w * A1[None], -w * h * A1[None]], axis=2)  # (c, K, 2 (N + 1))
            _, Rm = np.linalg.qr(_stacked(A))
            blocks.append(Rm[:, N + 1:, N + 1:].reshape(-1, N + 1))
        # relaxation: the weighted sum of sigma's real part over the samples is fixed, which
        # keeps the trivial solution out without fixing sigma's constant term
        scale = float(np.linalg.norm(weight * H)) / np.sqrt(K * R)
        norm = R * scale * np.real(A1.sum(axis=0)) / K
        M = np.vstack(blocks + [norm[None]])
        rhs = np.zeros(M.shape[0])
        rhs[-1] = R * scale
        x = np.linalg.lstsq(M, rhs, rcond=None)[0]
        c_sigma, d_sigma = x[:N], x[N]
        if abs(d_sigma) < 1e-8:
            d_sigma = 1e-8 if d_sigma >= 0 else -1e-8
        Am, bv = _state_form(poles)
        poles = _sorted_poles(np.linalg.eigvals(Am - np.outer(bv, c_sigma) / d_sigma))
        if progress:
            progress(it + 1, n_iter)
    return poles


def _complex_residues(poles: CArray, coef: FArray) -> CArray:
    """(n_poles, R) residues from the basis's real coefficients (N, R)."""
    out = np.empty((poles.size, coef.shape[1]), dtype=complex)
    i = 0
    for k, p in enumerate(poles):
        if p.imag == 0:
            out[k] = coef[i]
            i += 1
        else:
            out[k] = coef[i] + 1j * coef[i + 1]
            i += 2
    return out


def fit_residues(s: CArray, H: CArray, weight: FArray, poles: CArray, chunk: int = 256) -> tuple[CArray, FArray]:
    """Residues (n_poles, R) and constants (R,) of every response for fixed poles.

    ``weight`` (K,) is one weight shared by all responses (one factorisation for all of
    them); (K, R) weights each response on its own."""
    phi = basis(s, poles)
    A1 = np.hstack([phi, np.ones((s.size, 1))])
    if weight.ndim == 1:
        coef = np.linalg.lstsq(_stacked(weight[:, None] * A1), _stacked(weight[:, None] * H), rcond=None)[0]
    else:
        coef = np.empty((A1.shape[1], H.shape[1]))
        for r0 in range(0, H.shape[1], chunk):
            w = weight[:, r0:r0 + chunk].T[:, :, None]  # (c, K, 1)
            Q, Rm = np.linalg.qr(_stacked(w * A1[None]))
            rhs = np.einsum("ckn,ck->cn", Q, _stacked((w[:, :, 0] * H[:, r0:r0 + chunk].T).T).T)
            coef[:, r0:r0 + chunk] = np.linalg.solve(Rm, rhs[:, :, None])[:, :, 0].T
    return _complex_residues(poles, coef[:-1]), coef[-1]


def evaluate(s: CArray, poles: CArray, residues: CArray, constant: FArray) -> CArray:
    """(K, R) responses of the rational model at ``s``."""
    out = np.zeros((s.size, residues.shape[1]), dtype=complex) + constant
    for p, r in zip(poles, residues):
        if p.imag == 0:
            out += r.real / (s[:, None] - p.real)
        else:
            out += r / (s[:, None] - p) + np.conj(r) / (s[:, None] - np.conj(p))
    return out


__all__ = ["basis", "evaluate", "fit_residues", "n_columns", "relocate_poles", "starting_poles"]
