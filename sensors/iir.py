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


_CHUNK = 256  # samples per span: every stage's signals of one span stay in L1


@njit(cache=True)
def _fir_into(out: NDArray[np.float64], ext: NDArray[np.float64], start: int, taps: NDArray[np.float64]) -> None:
    """out[i] += sum_j taps[j] ext[start + i - j], four taps per pass over the samples
    (the loop over samples innermost, where it vectorises; each output the same sum in
    the same order for any n, so for any cut of the record into blocks)."""
    m = out.size
    nt = taps.size
    b = start
    j = 0
    while j + 4 <= nt:
        t0 = taps[j]
        t1 = taps[j + 1]
        t2 = taps[j + 2]
        t3 = taps[j + 3]
        s0 = ext[b - j:b - j + m]
        s1 = ext[b - j - 1:b - j - 1 + m]
        s2 = ext[b - j - 2:b - j - 2 + m]
        s3 = ext[b - j - 3:b - j - 3 + m]
        for i in range(m):
            out[i] += (t0 * s0[i] + t1 * s1[i]) + (t2 * s2[i] + t3 * s3[i])
        j += 4
    while j < nt:
        t = taps[j]
        seg = ext[b - j:b - j + m]
        for i in range(m):
            out[i] += t * seg[i]
        j += 1


@njit(cache=True)
def _symmetric_fir(out: NDArray[np.float64], ext: NDArray[np.float64], start: int, band: NDArray[np.float64]) -> None:
    """out[i] = sum_j band[j] ext[start + i - j] for a symmetric ``band`` of odd length,
    folded (band[j] (x[i - j] + x[i - L + 1 + j])), four tap pairs per pass."""
    m = out.size
    nb = band.size
    half = nb // 2
    L = nb - 1
    mid = ext[start - half:start - half + m]
    tm = band[half]
    for i in range(m):
        out[i] = tm * mid[i]
    j = 0
    while j + 4 <= half:
        t0 = band[j]
        t1 = band[j + 1]
        t2 = band[j + 2]
        t3 = band[j + 3]
        a0 = ext[start - j:start - j + m]
        z0 = ext[start - L + j:start - L + j + m]
        a1 = ext[start - j - 1:start - j - 1 + m]
        z1 = ext[start - L + j + 1:start - L + j + 1 + m]
        a2 = ext[start - j - 2:start - j - 2 + m]
        z2 = ext[start - L + j + 2:start - L + j + 2 + m]
        a3 = ext[start - j - 3:start - j - 3 + m]
        z3 = ext[start - L + j + 3:start - L + j + 3 + m]
        for i in range(m):
            out[i] += (t0 * (a0[i] + z0[i]) + t1 * (a1[i] + z1[i])) + (t2 * (a2[i] + z2[i]) + t3 * (a3[i] + z3[i]))
        j += 4
    while j < half:
        t = band[j]
        a0 = ext[start - j:start - j + m]
        z0 = ext[start - L + j:start - L + j + m]
        for i in range(m):
            out[i] += t * (a0[i] + z0[i])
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
    updated in place. Every stage runs span by span (``_CHUNK`` samples), each span's
    stages in order, so a span's signals stay in cache. No fast-math: every output is
    the same sum in the same order however the record is cut into blocks."""
    n = x.shape[0]
    nm = e.shape[0]
    Lf = hist_f.shape[1]
    Lb = hist_b.shape[1]
    Lh = hist_h.shape[1]
    Lr = hist_r.shape[1]
    Lu = band.size - 1
    ef = np.empty((3, Lf + n))
    eb = np.empty((3, Lb + n))
    eh = np.empty((3, Lh + n))
    er = np.empty((nm, Lr + n))
    eu = np.empty((3, Lu + n))
    acc = np.zeros((nm, _CHUNK))
    out = np.empty(_CHUNK)
    for a in range(3):
        ef[a, :Lf] = hist_f[a]
        eb[a, :Lb] = hist_b[a]
        eh[a, :Lh] = hist_h[a]
        eu[a, :Lu] = hist_u[a]
    for j in range(nm):
        er[j, :Lr] = hist_r[j]
    fa, fb, fc = cols_f[0], cols_f[1], cols_f[2]
    ba, bb, bc = cols_b[0], cols_b[1], cols_b[2]
    for i in range(n):  # one pass over the rows of the readings
        ef[0, Lf + i] = x[i, fa]
        ef[1, Lf + i] = x[i, fb]
        ef[2, Lf + i] = x[i, fc]
        eb[0, Lb + i] = x[i, ba]
        eb[1, Lb + i] = x[i, bb]
        eb[2, Lb + i] = x[i, bc]
    for i0 in range(0, n, _CHUNK):
        m = min(_CHUNK, n - i0)
        for a in range(3):
            h = eh[a, Lh + i0:Lh + i0 + m]
            sb = eb[a, Lb + i0 - d1:Lb + i0 - d1 + m]
            for i in range(m):
                h[i] = sb[i]
            _fir_into(h, ef[a], Lf + i0, taps_r[a])
        for j in range(nm):
            r = er[j, Lr + i0:Lr + i0 + m]
            for i in range(m):
                r[i] = 0.0
            g = rhs_box[j]
            for a in range(3):
                w = e[j, a]
                if w == 0.0:
                    continue
                sf = ef[a, Lf + i0 - d1:Lf + i0 - d1 + m]
                h = eh[a, Lh + i0:Lh + i0 + m]
                for i in range(m):
                    r[i] += w * (sf[i] + g * h[i])
        for k in range(nm):
            ak = acc[k, :m]
            for i in range(m):
                ak[i] = 0.0
            for j in range(nm):
                _fir_into(ak, er[j], Lr + i0, taps_m[k, j])
        for a in range(3):
            u = eu[a, Lu + i0:Lu + i0 + m]
            sf = ef[a, Lf + i0 - d1 - d2:Lf + i0 - d1 - d2 + m]
            sh = eh[a, Lh + i0 - d2:Lh + i0 - d2 + m]
            for i in range(m):
                u[i] = sf[i] + mass * sh[i]
            for k in range(nm):
                w = reaction[k, a]
                if w == 0.0:
                    continue
                ak = acc[k]
                for i in range(m):
                    u[i] += w * ak[i]
            o = out[:m]
            _symmetric_fir(o, eu[a], Lu + i0, band)
            for i in range(m):
                y[i0 + i, col0 + a] = o[i]
    for a in range(3):
        hist_u[a] = eu[a, n:n + Lu]
        hist_f[a] = ef[a, n:n + Lf]
        hist_b[a] = eb[a, n:n + Lb]
        hist_h[a] = eh[a, n:n + Lh]
    for j in range(nm):
        hist_r[j] = er[j, n:n + Lr]
