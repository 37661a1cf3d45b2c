"""The rolling kernel's passes over the track's damped modes (numba).

With ``simulation.coupled_damping`` the track is carried as the real first-order form
of its damped modes (:class:`solver_bridge.damped_modes.RealForm`), so the pads' and
fastenings' non-proportional damping couples the crowded modes as in the direct solve
the hammer calibration uses. The kernel keeps its shape tables; its columns are each
complex pole pair's two real columns P and R (pair b: columns b and n_pairs + b, so a
pass over the pairs reads contiguous rows) followed by one column per real pole. Per
column j

    x_j        the state (X or Y of :class:`RealForm`),
    v_j        (A x)_j: sum_j column_j v_j is the modal velocity exactly (the
               feedthrough of the force sums to zero over the complete set of poles),
    f_j        -shape_j . F, the column's share of the contact forces F on the wheels,

so the contact's displacement and velocity are read as before, sum_j shape_j x_j and
sum_j shape_j v_j. The update is exact first-order hold,

    x+ = T x + G0 f + G1 f+,   v+ = A x+,   acceleration (A v + A B f)_j,

a 2 x 2 block per pair with A = [[sigma, omega], [-omega, sigma]], B = diag(1, -1).
Every matrix of a pair has two free numbers (T and A commute with the rotation; G0,
G1 and A G1 with B folded in are [[a, b], [b, -a]]), so ``pc`` (10, n_pairs) holds t0,
t1 (T = [[t0, t1], [-t1, t0]]), G0 (a, b), G1 (a, b), sigma, omega and A G1 (a, b):
less than half the table of general blocks (the pass's speed, though, is set by
its loops vectorising: see :func:`_pairs_end`). A real pole is one column: ``rc`` (6, n_real) t, g0, g1, lambda, lambda g1 and
lambda s (s its residue's sign). These functions mirror
:func:`solver_bridge.time_kernel._fused` and its siblings for the diagonal track;
:mod:`solver_bridge.rolling` builds the arrays (:func:`pair_tables`).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray


def pair_tables(T: NDArray[np.float64], G0: NDArray[np.float64], G1: NDArray[np.float64], sigma: NDArray[np.float64],
                omega: NDArray[np.float64]) -> NDArray[np.float64]:
    """The pairs' (10, n_pairs) table from their FOH matrices (n_pairs, 2, 2; input
    B = diag(1, -1) already applied) and poles."""
    A = np.zeros_like(T)
    A[:, 0, 0] = A[:, 1, 1] = sigma
    A[:, 0, 1] = omega
    A[:, 1, 0] = -omega
    AG1 = A @ G1
    for name, m in (("T", T), ("G0", G0), ("G1", G1), ("A G1", AG1)):
        skew = name == "T"
        ok = np.allclose(m[:, 1, 1], m[:, 0, 0] if skew else -m[:, 0, 0], rtol=1e-9, atol=1e-12 * np.abs(m).max()) \
            and np.allclose(m[:, 1, 0], -m[:, 0, 1] if skew else m[:, 0, 1], rtol=1e-9, atol=1e-12 * np.abs(m).max())
        if not ok:
            raise ValueError(f"the pairs' {name} lacks the structure the kernel assumes")
    return np.ascontiguousarray(np.stack([T[:, 0, 0], T[:, 0, 1], G0[:, 0, 0], G0[:, 0, 1], G1[:, 0, 0], G1[:, 0, 1],
                                          sigma, omega, AG1[:, 0, 0], AG1[:, 0, 1]]))


def real_tables(t: NDArray[np.float64], g0: NDArray[np.float64], g1: NDArray[np.float64], lam: NDArray[np.float64],
                sign: NDArray[np.float64]) -> NDArray[np.float64]:
    """The real poles' (6, n_real) table (their FOH scalars with the sign applied)."""
    return np.ascontiguousarray(np.stack([t, g0, g1, lam, lam * g1, lam * sign]))


@njit(cache=True, fastmath=True)
def predict_d(q, fm, pc, rc, qp, vp):
    """The predicted states of the next step from the end of this one: qp = T x + G0 f
    and vp = A qp."""
    npr = pc.shape[1]
    for b in range(npr):
        i = b
        j = b + npr
        f0 = fm[i]
        f1 = fm[j]
        y0 = pc[0, b] * q[i] + pc[1, b] * q[j] + pc[2, b] * f0 + pc[3, b] * f1
        y1 = -pc[1, b] * q[i] + pc[0, b] * q[j] + pc[3, b] * f0 - pc[2, b] * f1
        qp[i] = y0
        qp[j] = y1
        vp[i] = pc[6, b] * y0 + pc[7, b] * y1
        vp[j] = -pc[7, b] * y0 + pc[6, b] * y1
    for r in range(rc.shape[1]):
        m = 2 * npr + r
        y = rc[0, r] * q[m] + rc[1, r] * fm[m]
        qp[m] = y
        vp[m] = rc[3, r] * y


@njit(cache=True, fastmath=True)
def knot_compliance_d(shape, pc, rc, gq, gv):
    """Instantaneous compliance of the damped modes at a knot: G = sum over pairs of
    sum_ab G1[a, b] s_a s_b^T plus the real poles' g1 s s^T (and A G1 for the
    velocity); symmetric by construction."""
    npr = pc.shape[1]
    for i in range(3):
        si = shape[i]
        for jj in range(i, 3):
            sj = shape[jj]
            aq = 0.0
            av = 0.0
            for b in range(npr):
                c0 = b
                c1 = b + npr
                d = si[c0] * sj[c0] - si[c1] * sj[c1]
                o = si[c0] * sj[c1] + si[c1] * sj[c0]
                aq += pc[4, b] * d + pc[5, b] * o
                av += pc[8, b] * d + pc[9, b] * o
            for r in range(rc.shape[1]):
                m = 2 * npr + r
                p = si[m] * sj[m]
                aq += rc[2, r] * p
                av += rc[4, r] * p
            gq[i, jj] = aq
            gv[i, jj] = av
            gq[jj, i] = aq
            gv[jj, i] = av


@njit(cache=True, fastmath=True)
def _column_forces(fc, a0, b0, al0, a1, b1, al1, F):
    """fc = -(both wheels' interpolated shapes) . F for every column: one streaming
    combination of the twelve shape rows."""
    r0 = a0[0]
    r1 = a0[1]
    r2 = a0[2]
    r3 = b0[0]
    r4 = b0[1]
    r5 = b0[2]
    r6 = a1[0]
    r7 = a1[1]
    r8 = a1[2]
    r9 = b1[0]
    r10 = b1[1]
    r11 = b1[2]
    w0 = -(1.0 - al0) * F[0, 0]
    w1 = -(1.0 - al0) * F[0, 1]
    w2 = -(1.0 - al0) * F[0, 2]
    w3 = -al0 * F[0, 0]
    w4 = -al0 * F[0, 1]
    w5 = -al0 * F[0, 2]
    w6 = -(1.0 - al1) * F[1, 0]
    w7 = -(1.0 - al1) * F[1, 1]
    w8 = -(1.0 - al1) * F[1, 2]
    w9 = -al1 * F[1, 0]
    w10 = -al1 * F[1, 1]
    w11 = -al1 * F[1, 2]
    for m in range(fc.size):
        fc[m] = (w0 * r0[m] + w1 * r1[m] + w2 * r2[m] + w3 * r3[m] + w4 * r4[m] + w5 * r5[m]
                 + w6 * r6[m] + w7 * r7[m] + w8 * r8[m] + w9 * r9[m] + w10 * r10[m] + w11 * r11[m])


@njit(cache=True, fastmath=True)
def _pairs_end(XP, XR, YP, YR, pc, FP, FR, S0P, S0R, S1P, S1R, S2P, S2R, res):
    """The pairs' end of step and prediction of :func:`fused_d` over 1-D rows (the
    columns' forces FP, FR from :func:`_column_forces`), each half of every table its
    own argument; the next contact points' readout is its own pass
    (:func:`_pairs_read`). Split so, LLVM vectorises each loop: the same work in one
    loop over b and n_pairs + b of whole arrays ran 4-5x slower. res[0:3] the rail
    sensor (assigned)."""
    t0 = pc[0]
    t1 = pc[1]
    ga = pc[2]
    gb = pc[3]
    ha = pc[4]
    hb = pc[5]
    sg = pc[6]
    om = pc[7]
    ka = pc[8]
    kb = pc[9]
    ra0 = 0.0
    ra1 = 0.0
    ra2 = 0.0
    for b in range(XP.size):
        fi = FP[b]
        fj = FR[b]
        x0 = XP[b] + ha[b] * fi + hb[b] * fj
        x1 = XR[b] + hb[b] * fi - ha[b] * fj
        w0 = YP[b] + ka[b] * fi + kb[b] * fj
        w1 = YR[b] + kb[b] * fi - ka[b] * fj
        ac0 = sg[b] * (w0 + fi) + om[b] * (w1 - fj)
        ac1 = sg[b] * (w1 - fj) - om[b] * (w0 + fi)
        ra0 += S0P[b] * ac0 + S0R[b] * ac1
        ra1 += S1P[b] * ac0 + S1R[b] * ac1
        ra2 += S2P[b] * ac0 + S2R[b] * ac1
        y0 = t0[b] * x0 + t1[b] * x1 + ga[b] * fi + gb[b] * fj
        y1 = t0[b] * x1 - t1[b] * x0 + gb[b] * fi - ga[b] * fj
        XP[b] = y0
        XR[b] = y1
        YP[b] = sg[b] * y0 + om[b] * y1
        YR[b] = sg[b] * y1 - om[b] * y0
    res[0] = ra0
    res[1] = ra1
    res[2] = ra2


@njit(cache=True, fastmath=True)
def _pairs_read(XP, XR, YP, YR, C0P, C0R, C1P, C1R, C2P, C2R, U0P, U0R, U1P, U1R, U2P, U2R, W0P, W0R, W1P, W1R, W2P,
                W2R, V0P, V0R, V1P, V1R, V2P, V2R, be0, be1, res):
    """The next contact points' displacements and velocities from the pairs' predicted
    states (res[10:20], assigned; see :func:`_pairs_end`)."""
    u00 = 0.0
    u01 = 0.0
    u02 = 0.0
    v00 = 0.0
    v01 = 0.0
    u10 = 0.0
    u11 = 0.0
    u12 = 0.0
    v10 = 0.0
    v11 = 0.0
    for b in range(XP.size):
        y0 = XP[b]
        y1 = XR[b]
        z0 = YP[b]
        z1 = YR[b]
        e0i = C0P[b] + be0 * (U0P[b] - C0P[b])
        e1i = C1P[b] + be0 * (U1P[b] - C1P[b])
        e2i = C2P[b] + be0 * (U2P[b] - C2P[b])
        e0j = C0R[b] + be0 * (U0R[b] - C0R[b])
        e1j = C1R[b] + be0 * (U1R[b] - C1R[b])
        e2j = C2R[b] + be0 * (U2R[b] - C2R[b])
        g0i = W0P[b] + be1 * (V0P[b] - W0P[b])
        g1i = W1P[b] + be1 * (V1P[b] - W1P[b])
        g2i = W2P[b] + be1 * (V2P[b] - W2P[b])
        g0j = W0R[b] + be1 * (V0R[b] - W0R[b])
        g1j = W1R[b] + be1 * (V1R[b] - W1R[b])
        g2j = W2R[b] + be1 * (V2R[b] - W2R[b])
        u00 += e0i * y0 + e0j * y1
        u01 += e1i * y0 + e1j * y1
        u02 += e2i * y0 + e2j * y1
        v00 += e0i * z0 + e0j * z1
        v01 += e1i * z0 + e1j * z1
        u10 += g0i * y0 + g0j * y1
        u11 += g1i * y0 + g1j * y1
        u12 += g2i * y0 + g2j * y1
        v10 += g0i * z0 + g0j * z1
        v11 += g1i * z0 + g1j * z1
    res[10] = u00
    res[11] = u01
    res[12] = u02
    res[13] = v00
    res[14] = v01
    res[15] = u10
    res[16] = u11
    res[17] = u12
    res[18] = v10
    res[19] = v11


@njit(cache=True, fastmath=True, inline="always")
def fused_d(qp, vp, pc, rc, sensor, a0, b0, al0, a1, b1, al1, c0, d0, be0, c1, d1, be1, F, res, fc):
    """:func:`solver_bridge.time_kernel._fused` for the damped modes: end step n (states,
    the rail sensor's acceleration) and predict step n + 1 with the next contact
    points' displacements and velocities. res as there; fc (n_columns) is scratch for
    the columns' forces. The pairs go through :func:`_column_forces`,
    :func:`_pairs_end` and :func:`_pairs_read`, the few real poles through the loop
    here."""
    npr = pc.shape[1]
    nc = qp.size
    XP, XR, YP, YR = qp[:npr], qp[npr:2 * npr], vp[:npr], vp[npr:2 * npr]
    _column_forces(fc, a0, b0, al0, a1, b1, al1, F)
    _pairs_end(XP, XR, YP, YR, pc, fc[:npr], fc[npr:2 * npr],
               sensor[0, :npr], sensor[0, npr:2 * npr], sensor[1, :npr], sensor[1, npr:2 * npr], sensor[2, :npr],
               sensor[2, npr:2 * npr], res)
    _pairs_read(XP, XR, YP, YR,
                c0[0, :npr], c0[0, npr:2 * npr], c0[1, :npr], c0[1, npr:2 * npr], c0[2, :npr], c0[2, npr:2 * npr],
                d0[0, :npr], d0[0, npr:2 * npr], d0[1, :npr], d0[1, npr:2 * npr], d0[2, :npr], d0[2, npr:2 * npr],
                c1[0, :npr], c1[0, npr:2 * npr], c1[1, :npr], c1[1, npr:2 * npr], c1[2, :npr], c1[2, npr:2 * npr],
                d1[0, :npr], d1[0, npr:2 * npr], d1[1, :npr], d1[1, npr:2 * npr], d1[2, :npr], d1[2, npr:2 * npr],
                be0, be1, res)
    for m in range(2 * npr, nc):
        r = m - 2 * npr
        f = fc[m]
        x = qp[m] + rc[2, r] * f
        w = vp[m] + rc[4, r] * f
        ac = rc[3, r] * w + rc[5, r] * f
        res[0] += sensor[0, m] * ac
        res[1] += sensor[1, m] * ac
        res[2] += sensor[2, m] * ac
        y = rc[0, r] * x + rc[1, r] * f
        z = rc[3, r] * y
        qp[m] = y
        vp[m] = z
        for c in range(3):
            e = c0[c, m] + be0 * (d0[c, m] - c0[c, m])
            g = c1[c, m] + be1 * (d1[c, m] - c1[c, m])
            res[10 + c] += e * y
            res[15 + c] += g * y
            if c < 2:
                res[13 + c] += e * z
                res[18 + c] += g * z


@njit(cache=True, fastmath=True)
def end_states_d(ph, F, qp, vp, pc, rc, x, v, fm, acc):
    """The end-of-step states x, v, the columns' forces fm and accelerations acc from the
    predicted (qp, vp) and the contact forces F through both wheels' interpolated
    shapes ``ph`` (6, n_columns). Off the hot path: the last step of a call and the
    energy account."""
    npr = pc.shape[1]
    nc = qp.size
    for m in range(nc):
        fm[m] = -(ph[0, m] * F[0, 0] + ph[1, m] * F[0, 1] + ph[2, m] * F[0, 2]
                  + ph[3, m] * F[1, 0] + ph[4, m] * F[1, 1] + ph[5, m] * F[1, 2])
    for b in range(npr):
        i = b
        j = b + npr
        fi = fm[i]
        fj = fm[j]
        x[i] = qp[i] + pc[4, b] * fi + pc[5, b] * fj
        x[j] = qp[j] + pc[5, b] * fi - pc[4, b] * fj
        w0 = vp[i] + pc[8, b] * fi + pc[9, b] * fj
        w1 = vp[j] + pc[9, b] * fi - pc[8, b] * fj
        v[i] = w0
        v[j] = w1
        acc[i] = pc[6, b] * (w0 + fi) + pc[7, b] * (w1 - fj)
        acc[j] = pc[6, b] * (w1 - fj) - pc[7, b] * (w0 + fi)
    for r in range(nc - 2 * npr):
        m = 2 * npr + r
        x[m] = qp[m] + rc[2, r] * fm[m]
        v[m] = vp[m] + rc[4, r] * fm[m]
        acc[m] = rc[3, r] * v[m] + rc[5, r] * fm[m]


@njit(cache=True, fastmath=True)
def damping_power_d(cols, dmat, v, scratch):
    """The track's damping power (W per unit modal mass) from the columns' velocities:
    qdot = cols v in the kept modes' own coordinates, then qdot^T D qdot. O(n^2): only
    for the energy account."""
    n = cols.shape[0]
    for m in range(n):
        acc = 0.0
        cm = cols[m]
        for k in range(v.size):
            acc += cm[k] * v[k]
        scratch[m] = acc
    p = 0.0
    for m in range(n):
        dm = dmat[m]
        acc = 0.0
        for k in range(n):
            acc += dm[k] * scratch[k]
        p += scratch[m] * acc
    return p
