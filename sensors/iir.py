"""Streaming IIR cascades and FIR corrections for multi-channel blocks, compiled.

scipy's ``sosfilt`` pays a per-call cost that dominates for many short channels; the
instruments run one cascade per channel per block, so the inner loop lives here.
Sections are scipy's (b0, b1, b2, a0 = 1, a1, a2) rows, transposed direct form II as in
``sosfilt``; the states carry over between blocks (same output for one block or many).
:func:`modal_compensation` is the inertia compensation's FIR stages, with their input
histories as state.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

IDENTITY_SECTION = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])


def stack_sections(per_channel: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """(n_channels, n_sections, 6) from per-channel sos arrays of any lengths (padded
    with pass-through sections)."""
    ns = max(s.shape[0] for s in per_channel)
    out = np.tile(IDENTITY_SECTION, (len(per_channel), ns, 1))
    for c, s in enumerate(per_channel):
        out[c, : s.shape[0]] = s
    return out


_LANES = 8  # channels per pass; a compile-time width lets the section loop vectorise


@njit(cache=True, fastmath=True)
def cascade(x: NDArray[np.float64], sos: NDArray[np.float64], zi: NDArray[np.float64], y: NDArray[np.float64]) -> None:
    """y[:, c] = channel c's cascade sos[c] applied to x[:, c]; zi (n_channels,
    n_sections, 2) is updated in place."""
    n, nc = x.shape
    ns = sos.shape[1]
    for c0 in range(0, nc, _LANES):
        w = min(_LANES, nc - c0)
        coef = np.zeros((ns, 5, _LANES))
        z = np.zeros((ns, 2, _LANES))
        for c in range(w):
            for s in range(ns):
                coef[s, 0, c] = sos[c0 + c, s, 0]
                coef[s, 1, c] = sos[c0 + c, s, 1]
                coef[s, 2, c] = sos[c0 + c, s, 2]
                coef[s, 3, c] = sos[c0 + c, s, 4]
                coef[s, 4, c] = sos[c0 + c, s, 5]
                z[s, 0, c] = zi[c0 + c, s, 0]
                z[s, 1, c] = zi[c0 + c, s, 1]
        row = np.zeros(_LANES)
        for i in range(n):
            for c in range(w):
                row[c] = x[i, c0 + c]
            for s in range(ns):
                for c in range(_LANES):
                    v = row[c]
                    yy = coef[s, 0, c] * v + z[s, 0, c]
                    z[s, 0, c] = coef[s, 1, c] * v - coef[s, 3, c] * yy + z[s, 1, c]
                    z[s, 1, c] = coef[s, 2, c] * v - coef[s, 4, c] * yy
                    row[c] = yy
            for c in range(w):
                y[i, c0 + c] = row[c]
        for c in range(w):
            for s in range(ns):
                zi[c0 + c, s, 0] = z[s, 0, c]
                zi[c0 + c, s, 1] = z[s, 1, c]


_CHUNK = 1024  # samples per pass of the tap loop: the output stays in L1


@njit(cache=True)
def _fir_into(out: NDArray[np.float64], ext: NDArray[np.float64], start: int, taps: NDArray[np.float64],
              scale: float) -> None:
    """out[i] += scale * sum_j taps[j] ext[start + i - j], four taps per pass over a
    chunk of samples (the loop over samples innermost, where it vectorises; each output
    the same sum in the same order for any n, so for any cut of the record into blocks)."""
    n = out.size
    nt = taps.size
    for c0 in range(0, n, _CHUNK):
        m = min(_CHUNK, n - c0)
        o = out[c0:c0 + m]
        b = start + c0
        j = 0
        while j + 4 <= nt:
            t0 = scale * taps[j]
            t1 = scale * taps[j + 1]
            t2 = scale * taps[j + 2]
            t3 = scale * taps[j + 3]
            s0 = ext[b - j:b - j + m]
            s1 = ext[b - j - 1:b - j - 1 + m]
            s2 = ext[b - j - 2:b - j - 2 + m]
            s3 = ext[b - j - 3:b - j - 3 + m]
            for i in range(m):
                o[i] += (t0 * s0[i] + t1 * s1[i]) + (t2 * s2[i] + t3 * s3[i])
            j += 4
        while j < nt:
            t = scale * taps[j]
            seg = ext[b - j:b - j + m]
            for i in range(m):
                o[i] += t * seg[i]
            j += 1


@njit(cache=True)
def modal_compensation(x: NDArray[np.float64], cols_f: NDArray[np.int64], cols_b: NDArray[np.int64],
                       taps_r: NDArray[np.float64], d1: int, mass: float, e: NDArray[np.float64],
                       rhs_box: NDArray[np.float64], reaction: NDArray[np.float64], taps_m: NDArray[np.float64],
                       d2: int, band: NDArray[np.float64], hist_f: NDArray[np.float64], hist_b: NDArray[np.float64],
                       hist_h: NDArray[np.float64], hist_r: NDArray[np.float64], hist_u: NDArray[np.float64],
                       y: NDArray[np.float64], col0: int) -> None:
    """The inertia compensation of one wheel (:class:`sensors.dynamometer.InertiaCompensation`),
    with f_a = x[:, cols_f[a]] (dynamometer, a = x, y, z) and b_a = x[:, cols_b[a]] (box):

        h_a    = b_a[i - d1] + (taps_r[a] * f_a)[i]                 hub acceleration
        rhs_j  = sum_a e[j, a] (f_a[i - d1] + rhs_box[j] h_a[i])     per hub-riding mode j
        acc_k  = sum_j (taps_m[k, j] * rhs_j)[i]                     mode accelerations
        u_a    = f_a[i - d1 - d2] + mass h_a[i - d2] + sum_k reaction[k, a] acc_k[i]
        y[i, col0 + a] = (band * u_a)[i]    (band: a symmetric, linear-phase FIR, folded)

    ``hist_*`` hold each signal's last samples, oldest first (f: at least
    max(len(taps_r) - 1, d1 + d2); b: d1; h: d2; rhs: len(taps_m) - 1; u: len(band) - 1),
    updated in place. No fast-math: every output is the same sum in the same order
    however the record is cut into blocks."""
    n = x.shape[0]
    nm = e.shape[0]
    Lf = hist_f.shape[1]
    Lb = hist_b.shape[1]
    Lh = hist_h.shape[1]
    Lr = hist_r.shape[1]
    nb = band.size
    Lu = nb - 1
    half = nb // 2
    ef = np.empty((3, Lf + n))
    eb = np.empty((3, Lb + n))
    eh = np.empty((3, Lh + n))
    er = np.empty((nm, Lr + n))
    eu = np.empty(Lu + n)
    acc = np.zeros((nm, n))
    for a in range(3):
        ef[a, :Lf] = hist_f[a]
        eb[a, :Lb] = hist_b[a]
        eh[a, :Lh] = hist_h[a]
        for i in range(n):
            ef[a, Lf + i] = x[i, cols_f[a]]
            eb[a, Lb + i] = x[i, cols_b[a]]
        h = eh[a, Lh:]
        sb = eb[a, Lb - d1:Lb - d1 + n]
        for i in range(n):
            h[i] = sb[i]
        _fir_into(h, ef[a], Lf, taps_r[a], 1.0)
    for j in range(nm):
        er[j, :Lr] = hist_r[j]
        r = er[j, Lr:]
        for i in range(n):
            r[i] = 0.0
        for a in range(3):
            w = e[j, a]
            if w == 0.0:
                continue
            sf = ef[a, Lf - d1:Lf - d1 + n]
            h = eh[a, Lh:]
            g = rhs_box[j]
            for i in range(n):
                r[i] += w * (sf[i] + g * h[i])
    for k in range(nm):
        for j in range(nm):
            _fir_into(acc[k], er[j], Lr, taps_m[k, j], 1.0)
    out = np.empty(n)
    for a in range(3):
        eu[:Lu] = hist_u[a]
        u = eu[Lu:]
        sf = ef[a, Lf - d1 - d2:Lf - d1 - d2 + n]
        sh = eh[a, Lh - d2:Lh - d2 + n]
        for i in range(n):
            u[i] = sf[i] + mass * sh[i]
        for k in range(nm):
            w = reaction[k, a]
            if w == 0.0:
                continue
            ak = acc[k]
            for i in range(n):
                u[i] += w * ak[i]
        for i in range(n):
            out[i] = band[half] * eu[half + i]
        for j in range(half):
            t = band[j]
            lo = eu[Lu - j:Lu - j + n]
            hi = eu[j:j + n]
            for i in range(n):
                out[i] += t * (lo[i] + hi[i])
        for i in range(n):
            y[i, col0 + a] = out[i]
        hist_u[a] = eu[n:n + Lu]
        hist_f[a] = ef[a, n:n + Lf]
        hist_b[a] = eb[a, n:n + Lb]
        hist_h[a] = eh[a, n:n + Lh]
    for j in range(nm):
        hist_r[j] = er[j, n:n + Lr]
