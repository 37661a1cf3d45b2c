"""Exact first-order-hold discretisation of linear systems: the input taken linear over
each step (the rolling kernel's contact forces are known at both ends of a step after
its implicit solve), so a mode is stepped without error for that input at any step."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray


def foh(A: NDArray[np.float64], B: NDArray[np.float64], dt: float) -> tuple[NDArray, NDArray, NDArray]:
    """Exact first-order-hold discretisation: x+ = Phi x + B0 u + B1 u+ (batched)."""
    n, m = A.shape[-1], B.shape[-1]
    batch = A.shape[:-2]
    aug = np.zeros(batch + (n + 2 * m, n + 2 * m))
    aug[..., :n, :n] = A * dt
    aug[..., :n, n : n + m] = B * dt
    aug[..., n : n + m, n + m :] = np.eye(m)
    E = sla.expm(aug)
    phi = E[..., :n, :n]
    g1 = E[..., :n, n : n + m]
    g2 = E[..., :n, n + m :]
    return phi, g1 - g2, g2


def modal_foh(omega: NDArray[np.float64], zeta: NDArray[np.float64], dt: float) -> tuple[NDArray, ...]:
    """FOH coefficients of unit-mass oscillators: p11, p12, p21, p22, b0q, b0v, b1q, b1v."""
    nm = omega.size
    A = np.zeros((nm, 2, 2))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = -(omega**2)
    A[:, 1, 1] = -2.0 * zeta * omega
    B = np.zeros((nm, 2, 1))
    B[:, 1, 0] = 1.0
    P, B0, B1 = foh(A, B, dt)
    c = np.ascontiguousarray
    return (c(P[:, 0, 0]), c(P[:, 0, 1]), c(P[:, 1, 0]), c(P[:, 1, 1]), c(B0[:, 0, 0]), c(B0[:, 1, 0]),
            c(B1[:, 0, 0]), c(B1[:, 1, 0]))


__all__ = ["foh", "modal_foh"]
