"""Compiled inner loop of the rolling simulation (numba).

One step advances the reduced track (exact first-order-hold discretisation per mode),
both wheel assemblies (exact FOH of their small linear models) and solves the two
non-linear contacts implicitly (Newton on the three force components at the end of
the step), so the stiff Hertz spring and the creep "dampers" (f11 / V is about 10^5
N s/m) cannot destabilise the step. The moving contact sees the track through mode
shapes at knots every ``knot_m`` along the rail, linearly interpolated in between
(the beam's own Hermite interpolation is used at the knots).

Everything here is plain arrays; :mod:`solver_bridge.rolling` builds them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from solver_bridge.damped_kernel import (
    _column_forces,
    damping_power_d,
    end_states_d,
    fused_d,
    knot_compliance_d,
    predict_d,
)


@njit(cache=True, fastmath=False)
def head_weights_nb(xi, L, h, out):
    n1 = 1 - 3 * xi**2 + 2 * xi**3
    n2 = L * (xi - 2 * xi**2 + xi**3)
    n3 = 3 * xi**2 - 2 * xi**3
    n4 = L * (-(xi**2) + xi**3)
    d1 = (-6 * xi + 6 * xi**2) / L
    d2 = 1 - 4 * xi + 3 * xi**2
    d3 = (6 * xi - 6 * xi**2) / L
    d4 = -2 * xi + 3 * xi**2
    la = 1 - xi
    lb = xi
    out[:, :] = 0.0
    out[2, 2] = n1
    out[2, 4] = -n2
    out[2, 8] = n3
    out[2, 10] = -n4
    out[1, 1] = n1
    out[1, 5] = n2
    out[1, 7] = n3
    out[1, 11] = n4
    out[1, 3] = -h * la
    out[1, 9] = -h * lb
    out[0, 0] = la
    out[0, 6] = lb
    out[0, 2] = -h * d1
    out[0, 4] = h * d2
    out[0, 8] = -h * d3
    out[0, 10] = h * d4


@njit(cache=True, fastmath=True)
def knot_compliance(shape, b1q, b1v, gq, gv, accumulate):
    """Instantaneous compliance of the track at a knot: G = sum_m B1_m phi phi^T (added
    to gq, gv when ``accumulate``: the lumped oscillators on top of the exact modes)."""
    nm = shape.shape[1]
    for i in range(3):
        si = shape[i]
        for j in range(i, 3):
            sj = shape[j]
            aq = 0.0
            av = 0.0
            for m in range(nm):
                p = si[m] * sj[m]
                aq += b1q[m] * p
                av += b1v[m] * p
            if accumulate:
                aq += gq[i, j]
                av += gv[i, j]
            gq[i, j] = aq
            gv[i, j] = av
            gq[j, i] = aq
            gv[j, i] = av


@njit(cache=True)
def contact_law(F, dp, wp, Hq, Hv, rough, c_h, f11, f22, f23, spin, mu, psi, v, d0ref, out):
    """Force on the wheel implied by a trial force F (fixed point F = law(F)).

    Kalker's linear law (solver_bridge.contact) at the instantaneous patch, Fx = -f11 nux,
    Fy = -f22 nuy - f23 spin, saturated by Shen-Hedrick-Elkins to mu N; ``spin`` is the
    spin creepage, 1/m (solver_bridge.contact.ring_spin_creepage)."""
    d0 = dp[0] + Hq[0, 0] * F[0] + Hq[0, 1] * F[1] + Hq[0, 2] * F[2]
    d1 = dp[1] + Hq[1, 0] * F[0] + Hq[1, 1] * F[1] + Hq[1, 2] * F[2]
    d2 = dp[2] + Hq[2, 0] * F[0] + Hq[2, 1] * F[1] + Hq[2, 2] * F[2]
    w0 = wp[0] + Hv[0, 0] * F[0] + Hv[0, 1] * F[1] + Hv[0, 2] * F[2]
    w1 = wp[1] + Hv[1, 0] * F[0] + Hv[1, 1] * F[1] + Hv[1, 2] * F[2]
    delta = rough - d2
    n = c_h * delta * math.sqrt(delta) if delta > 0.0 else 0.0
    nux = w0 / v
    nuy = w1 / v + psi
    # Kalker coefficients scale with the patch area a*b, which for Hertz goes as N^(2/3)
    # (the semi-axis ratio stays): with f11, f22 given at the preload n0 = c_h delta0^1.5
    # this is f * delta/delta0, and f23 (a b)^1.5 goes as area^1.5. This is how the
    # normal dynamics couple into Fx and Fy.
    area = delta / d0ref if delta > 0.0 else 0.0
    fx = -f11 * area * nux
    fy = -f22 * area * nuy - f23 * area * math.sqrt(area) * spin
    fr = math.sqrt(fx * fx + fy * fy)
    lim = mu * n
    if fr > 1e-12 and lim > 0.0:
        u = fr / lim
        sat = lim * u * (1.0 - u / 3.0 + u * u / 27.0) if u < 3.0 else lim
        eps = sat / fr
    elif lim > 0.0:
        eps = 1.0
    else:
        eps = 0.0
    out[0] = eps * fx
    out[1] = eps * fy
    out[2] = n
    return delta


@njit(cache=True)
def _inv3(J, out):
    """out = J^-1 (3 x 3, by cofactors)."""
    a, b, c = J[0, 0], J[0, 1], J[0, 2]
    d, e, f = J[1, 0], J[1, 1], J[1, 2]
    g, h, i = J[2, 0], J[2, 1], J[2, 2]
    A = e * i - f * h
    B = -(d * i - f * g)
    C = d * h - e * g
    inv = 1.0 / (a * A + b * B + c * C)
    out[0, 0] = A * inv
    out[0, 1] = (c * h - b * i) * inv
    out[0, 2] = (b * f - c * e) * inv
    out[1, 0] = B * inv
    out[1, 1] = (a * i - c * g) * inv
    out[1, 2] = (c * d - a * f) * inv
    out[2, 0] = C * inv
    out[2, 1] = (b * g - a * h) * inv
    out[2, 2] = (a * e - b * d) * inv


CHORD_RATE = 0.1  # a chord iteration must cut the residual by this much, else the Jacobian is rebuilt
# contact solve: residual tolerance relative to Fz, 1e-7 (0.5 mN at the preload); against
# 1e-9 the forces and accelerations move by under 0.5 mN and 0.003 m/s2, 80 dB or more
# below the signal in every 5-10 kHz band, at 1.5 fewer law evaluations per solve
TOL = 1e-7
# iterations a contact solve may take; one that stops here without meeting TOL is counted
# (work[9, 0], and per wheel in advance's energy[12 + k]) and reported by the run
MAX_CONTACT_ITER = 40


@njit(cache=True)
def solve_contact_chord(F, dp, wp, Hq, Hv, rough, c_h, f11, f22, f23, spin, mu, psi, v, d0ref, work, Jinv, max_iter):
    """F - law(F) = 0 by chord iterations with the inverse Jacobian ``Jinv`` of an
    earlier step (it changes little from one 20 us step to the next), so an iteration
    costs one law evaluation instead of four. The Jacobian is rebuilt by finite
    differences when the chord stalls (a contact loss, saturation setting in) and at
    the first call (Jinv[0, 0] == 0). ``work`` is a (10, 3) scratch array (rows 8 and 9:
    counters - solves, iterations, Jacobian rebuilds; solves that stopped after
    ``max_iter`` iterations without meeting the tolerance), so the step allocates
    nothing. Returns the penetration; the force is left in F either way."""
    g = work[0]
    gp = work[1]
    R = work[2]
    J = work[4:7]
    work[8, 0] += 1.0
    delta = 0.0
    last = 1e300
    fresh = Jinv[0, 0] == 0.0
    nsame = 0  # chord steps taken with the present Jinv (its contraction is measured after one)
    it = 0
    converged = False
    for it in range(max_iter):
        delta = contact_law(F, dp, wp, Hq, Hv, rough, c_h, f11, f22, f23, spin, mu, psi, v, d0ref, g)
        for i in range(3):
            R[i] = F[i] - g[i]
        res = abs(R[0]) + abs(R[1]) + abs(R[2])
        tol = TOL * (abs(F[2]) + 1.0)
        if res < tol:
            converged = True
            break
        rate = res / last
        if fresh or (nsame > 0 and rate > CHORD_RATE):
            # rebuild the Jacobian at this iterate (finite differences)
            for j in range(3):
                hj = 1e-6 * (abs(F[j]) + 1.0)
                old = F[j]
                F[j] = old + hj
                contact_law(F, dp, wp, Hq, Hv, rough, c_h, f11, f22, f23, spin, mu, psi, v, d0ref, gp)
                F[j] = old
                for i in range(3):
                    J[i, j] = (1.0 if i == j else 0.0) - (gp[i] - g[i]) / hj
            _inv3(J, Jinv)
            fresh = False
            nsame = 0
            work[8, 2] += 1.0  # Jacobian rebuilds (diagnostics)
        measured = nsame > 0
        last = res
        d0 = Jinv[0, 0] * R[0] + Jinv[0, 1] * R[1] + Jinv[0, 2] * R[2]
        d1 = Jinv[1, 0] * R[0] + Jinv[1, 1] * R[1] + Jinv[1, 2] * R[2]
        d2 = Jinv[2, 0] * R[0] + Jinv[2, 1] * R[1] + Jinv[2, 2] * R[2]
        F[0] -= d0
        F[1] -= d1
        F[2] -= d2
        nsame += 1
        if F[2] < 0.0:
            F[2] = 0.0
            nsame = 0  # clipped: the next residual says nothing of the chord's rate
        elif measured and rate * res < 0.1 * tol:
            # the chord contracts the residual by its measured rate: after this step it is
            # predicted ten times below the tolerance, so it is not evaluated again (one
            # law evaluation saved per solve)
            converged = True
            break
    work[8, 1] += it + 1
    if not converged:
        work[9, 0] += 1.0
    return delta


@njit(cache=True, fastmath=True)
def _pass1(q, qd, fm, p11, p12, p21, p22, b0q, b0v, qp, vp, sa, sb, al, ph, out):
    """Predicted modal state (stored in qp, vp) fused with the first wheel's contact
    point: ph = sa + al (sb - sa) per component; out = (ux, uy, uz, vx, vy)."""
    ux = 0.0
    uy = 0.0
    uz = 0.0
    vx = 0.0
    vy = 0.0
    sa0 = sa[0]
    sa1 = sa[1]
    sa2 = sa[2]
    sb0 = sb[0]
    sb1 = sb[1]
    sb2 = sb[2]
    ph0 = ph[0]
    ph1 = ph[1]
    ph2 = ph[2]
    for m in range(q.size):
        qn = p11[m] * q[m] + p12[m] * qd[m] + b0q[m] * fm[m]
        vn = p21[m] * q[m] + p22[m] * qd[m] + b0v[m] * fm[m]
        qp[m] = qn
        vp[m] = vn
        a0 = sa0[m] + al * (sb0[m] - sa0[m])
        a1 = sa1[m] + al * (sb1[m] - sa1[m])
        a2 = sa2[m] + al * (sb2[m] - sa2[m])
        ph0[m] = a0
        ph1[m] = a1
        ph2[m] = a2
        ux += a0 * qn
        uy += a1 * qn
        uz += a2 * qn
        vx += a0 * vn
        vy += a1 * vn
    out[0] = ux
    out[1] = uy
    out[2] = uz
    out[3] = vx
    out[4] = vy


@njit(cache=True, fastmath=True)
def _pass1b(qp, vp, sa, sb, al, ph, out):
    """The second wheel's contact point from the predicted state."""
    ux = 0.0
    uy = 0.0
    uz = 0.0
    vx = 0.0
    vy = 0.0
    sa0 = sa[0]
    sa1 = sa[1]
    sa2 = sa[2]
    sb0 = sb[0]
    sb1 = sb[1]
    sb2 = sb[2]
    ph0 = ph[0]
    ph1 = ph[1]
    ph2 = ph[2]
    for m in range(qp.size):
        qn = qp[m]
        vn = vp[m]
        a0 = sa0[m] + al * (sb0[m] - sa0[m])
        a1 = sa1[m] + al * (sb1[m] - sa1[m])
        a2 = sa2[m] + al * (sb2[m] - sa2[m])
        ph0[m] = a0
        ph1[m] = a1
        ph2[m] = a2
        ux += a0 * qn
        uy += a1 * qn
        uz += a2 * qn
        vx += a0 * vn
        vy += a1 * vn
    out[0] = ux
    out[1] = uy
    out[2] = uz
    out[3] = vx
    out[4] = vy


@njit(cache=True, fastmath=True)
def _update_sensor(ph, F, qp, vp, b1q, b1v, two_zw, omega2, sensor, fm, q, qd, out, o):
    """End-of-step modal forces and state, the track's damping power, and the rail
    sensor's acceleration (written to out[o])."""
    f0 = F[0, 0]
    f1 = F[0, 1]
    f2 = F[0, 2]
    g0 = F[1, 0]
    g1 = F[1, 1]
    g2 = F[1, 2]
    p0 = ph[0]
    p1 = ph[1]
    p2 = ph[2]
    p3 = ph[3]
    p4 = ph[4]
    p5 = ph[5]
    s0 = sensor[0]
    s1 = sensor[1]
    s2 = sensor[2]
    d = 0.0
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    for m in range(qp.size):
        f = -(p0[m] * f0 + p1[m] * f1 + p2[m] * f2 + p3[m] * g0 + p4[m] * g1 + p5[m] * g2)
        fm[m] = f
        vn = vp[m] + b1v[m] * f
        qn = qp[m] + b1q[m] * f
        q[m] = qn
        qd[m] = vn
        d += two_zw[m] * vn * vn
        a = f - two_zw[m] * vn - omega2[m] * qn
        a0 += s0[m] * a
        a1 += s1[m] * a
        a2 += s2[m] * a
    out[o, 0] = a0
    out[o, 1] = a1
    out[o, 2] = a2
    return d


@njit(cache=True, fastmath=True)
def _energy_rates(qp, vp, b1q, b1v, two_zw, a0, b0, al0, a1, b1, al1, F, res):
    """The energy account's track terms at the end of the step (before :func:`_fused`
    overwrites the predicted state): res[3] the track's damping power, res[4:7] wheel 0
    (rail velocity x, y at the contact, slope numerator), res[7:10] wheel 1."""
    f00 = F[0, 0]
    f01 = F[0, 1]
    f02 = F[0, 2]
    f10 = F[1, 0]
    f11 = F[1, 1]
    f12 = F[1, 2]
    A00 = a0[0]
    A01 = a0[1]
    A02 = a0[2]
    B00 = b0[0]
    B01 = b0[1]
    B02 = b0[2]
    A10 = a1[0]
    A11 = a1[1]
    A12 = a1[2]
    B10 = b1[0]
    B11 = b1[1]
    B12 = b1[2]
    dmp = 0.0
    w0x = 0.0
    w0y = 0.0
    sl0 = 0.0
    w1x = 0.0
    w1y = 0.0
    sl1 = 0.0
    for m in range(qp.size):
        h00 = A00[m] + al0 * (B00[m] - A00[m])
        h01 = A01[m] + al0 * (B01[m] - A01[m])
        h02 = A02[m] + al0 * (B02[m] - A02[m])
        h10 = A10[m] + al1 * (B10[m] - A10[m])
        h11 = A11[m] + al1 * (B11[m] - A11[m])
        h12 = A12[m] + al1 * (B12[m] - A12[m])
        f = -(h00 * f00 + h01 * f01 + h02 * f02 + h10 * f10 + h11 * f11 + h12 * f12)
        q = qp[m] + b1q[m] * f
        v = vp[m] + b1v[m] * f
        dmp += two_zw[m] * v * v
        w0x += h00 * v
        w0y += h01 * v
        sl0 += (B02[m] - A02[m]) * q
        w1x += h10 * v
        w1y += h11 * v
        sl1 += (B12[m] - A12[m]) * q
    res[3] = dmp
    res[4] = w0x
    res[5] = w0y
    res[6] = sl0
    res[7] = w1x
    res[8] = w1y
    res[9] = sl1


# inlined: a call marshals its 27 arrays every step (about 0.3 us)
@njit(cache=True, fastmath=True)
def _modes_end(qp, vp, p11, p12, p21, p22, b0q, b0v, b1q, b1v, two_zw, omega2, S0, S1, S2, fc, res):
    """The modes' end of step n and prediction of step n + 1 (:func:`_fused`) from the
    modal forces ``fc``; res[0:3] the rail sensor's acceleration (assigned)."""
    ra0 = 0.0
    ra1 = 0.0
    ra2 = 0.0
    for m in range(qp.size):
        f = fc[m]
        q = qp[m] + b1q[m] * f
        v = vp[m] + b1v[m] * f
        acc = f - two_zw[m] * v - omega2[m] * q
        ra0 += S0[m] * acc
        ra1 += S1[m] * acc
        ra2 += S2[m] * acc
        qp[m] = p11[m] * q + p12[m] * v + b0q[m] * f
        vp[m] = p21[m] * q + p22[m] * v + b0v[m] * f
    res[0] = ra0
    res[1] = ra1
    res[2] = ra2


@njit(cache=True, fastmath=True)
def _modes_read(Q, V, C00, C01, C02, D00, D01, D02, C10, C11, C12, D10, D11, D12, be0, be1, res):
    """The next contact points' displacements and velocities from the predicted modal
    states (res[10:20], assigned; see :func:`_fused`)."""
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
    for m in range(Q.size):
        qn = Q[m]
        vn = V[m]
        e0 = C00[m] + be0 * (D00[m] - C00[m])
        e1 = C01[m] + be0 * (D01[m] - C01[m])
        e2 = C02[m] + be0 * (D02[m] - C02[m])
        g0 = C10[m] + be1 * (D10[m] - C10[m])
        g1 = C11[m] + be1 * (D11[m] - C11[m])
        g2 = C12[m] + be1 * (D12[m] - C12[m])
        u00 += e0 * qn
        u01 += e1 * qn
        u02 += e2 * qn
        v00 += e0 * vn
        v01 += e1 * vn
        u10 += g0 * qn
        u11 += g1 * qn
        u12 += g2 * qn
        v10 += g0 * vn
        v11 += g1 * vn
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
def _fused(qp, vp, p11, p12, p21, p22, b0q, b0v, b1q, b1v, two_zw, omega2, sensor,
           a0, b0, al0, a1, b1, al1, c0, d0, be0, c1, d1, be1, F, res, fc):
    """One step's work over the modes: end step n and predict step n + 1.

    Ends step n: modal force from both contacts' forces ``F`` through the step's
    interpolated shapes (wheel 0: a0 + al0 (b0 - a0), wheel 1 likewise), the state
    (qp, vp) + B1 f and the rail sensor's acceleration. Predicts step n + 1:
    (qp, vp) <- P (q, v) + B0 f in place, and the next contact points' displacements
    and velocities through (c + be (d - c)). Three passes over 1-D rows - the modal
    forces into the scratch ``fc`` (:func:`solver_bridge.damped_kernel._column_forces`),
    the states (:func:`_modes_end`), the readout (:func:`_modes_read`): so split, LLVM
    vectorises each loop, and the whole ran 12.9 -> 10.7 us per step on the default rig
    against one fused loop (bench/track_pass.py). The energy account's terms are not here
    but in :func:`_energy_rates`, called before it only when the account is kept.

    res: [0:3] sensor acceleration, [10:15] wheel 0 next (ux, uy, uz, vx, vy), [15:20]
    wheel 1 next."""
    _column_forces(fc, a0, b0, al0, a1, b1, al1, F)
    _modes_end(qp, vp, p11, p12, p21, p22, b0q, b0v, b1q, b1v, two_zw, omega2, sensor[0], sensor[1], sensor[2], fc,
               res)
    _modes_read(qp, vp, c0[0], c0[1], c0[2], d0[0], d0[1], d0[2], c1[0], c1[1], c1[2], d1[0], d1[1], d1[2], be0, be1,
                res)


@njit(cache=True, fastmath=True)
def _energy_rates_d(qp, vp, pc, rc, knots, slot_now, al, F, res, cols, dmat, phi, xs, vs, fs, accs, scratch):
    """:func:`_energy_rates` for the damped modes (solver_bridge.damped_kernel): the
    end-of-step states into scratch (qp, vp are left as they are), the damping power in
    the kept modes' own coordinates, the wheels' rail velocities and slope numerators."""
    nw = F.shape[0]
    for k in range(nw):
        A = knots[k, slot_now[k]]
        B = knots[k, (slot_now[k] + 1) % 3]
        for c in range(3):
            for m in range(qp.size):
                phi[3 * k + c, m] = A[c, m] + al[k] * (B[c, m] - A[c, m])
    end_states_d(phi, F, qp, vp, pc, rc, xs, vs, fs, accs)
    res[3] = damping_power_d(cols, dmat, vs, scratch)
    for k in range(nw):
        A = knots[k, slot_now[k]]
        B = knots[k, (slot_now[k] + 1) % 3]
        res[4 + 3 * k] = np.dot(phi[3 * k], vs)
        res[5 + 3 * k] = np.dot(phi[3 * k + 1], vs)
        res[6 + 3 * k] = np.dot(B[2] - A[2], xs)


@njit(cache=True, fastmath=True)
def _table_at(table, arc, circ, pitch, out):
    """out = the lumped table (n_tab, 3, P) linearly interpolated at an arc."""
    n = table.shape[0]
    x = (arc % circ) / pitch
    i = int(math.floor(x))
    a = x - i
    i0 = i % n
    i1 = (i + 1) % n
    for c in range(3):
        r0 = table[i0, c]
        r1 = table[i1, c]
        o = out[c]
        for m in range(o.size):
            o[m] = r0[m] + a * (r1[m] - r0[m])


@njit(cache=True, fastmath=True)
def _pseudo_step(qp, vp, p11, p12, p21, p22, b0q, b0v, b1q, b1v, two_zw, omega2, F0, F1, F2,
                 a, b, ma, mb, al, c, d, be, predict, q, qd, fm, res, o, nxt):
    """One wheel's lumped oscillators through the end of a step and, if ``predict``,
    the prediction of the next (the same algebra as :func:`_fused` for one wheel); the
    rail sensor reads them through the interpolated readout ma + al (mb - ma).
    Adds to res: [0:3] sensor acceleration, [3] damping power, [o:o+3] (vrx, vry, slope
    numerator); when predicting, the next contact point's (ux, uy, uz, vx, vy) to nxt.
    Without ``predict`` the end-of-step state is written to (q, qd, fm)."""
    A0 = a[0]
    A1 = a[1]
    A2 = a[2]
    B0 = b[0]
    B1 = b[1]
    B2 = b[2]
    M0 = ma[0]
    M1 = ma[1]
    M2 = ma[2]
    N0 = mb[0]
    N1 = mb[1]
    N2 = mb[2]
    ra0 = 0.0
    ra1 = 0.0
    ra2 = 0.0
    dmp = 0.0
    wx = 0.0
    wy = 0.0
    sl = 0.0
    if predict:
        C0 = c[0]
        C1 = c[1]
        C2 = c[2]
        D0 = d[0]
        D1 = d[1]
        D2 = d[2]
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        v0 = 0.0
        v1 = 0.0
        for m in range(qp.size):
            h0 = A0[m] + al * (B0[m] - A0[m])
            h1 = A1[m] + al * (B1[m] - A1[m])
            h2 = A2[m] + al * (B2[m] - A2[m])
            f = -(h0 * F0 + h1 * F1 + h2 * F2)
            qq = qp[m] + b1q[m] * f
            v = vp[m] + b1v[m] * f
            dmp += two_zw[m] * v * v
            acc = f - two_zw[m] * v - omega2[m] * qq
            ra0 += (M0[m] + al * (N0[m] - M0[m])) * acc
            ra1 += (M1[m] + al * (N1[m] - M1[m])) * acc
            ra2 += (M2[m] + al * (N2[m] - M2[m])) * acc
            wx += h0 * v
            wy += h1 * v
            sl += (B2[m] - A2[m]) * qq
            qn = p11[m] * qq + p12[m] * v + b0q[m] * f
            vn = p21[m] * qq + p22[m] * v + b0v[m] * f
            qp[m] = qn
            vp[m] = vn
            e0 = C0[m] + be * (D0[m] - C0[m])
            e1 = C1[m] + be * (D1[m] - C1[m])
            e2 = C2[m] + be * (D2[m] - C2[m])
            u0 += e0 * qn
            u1 += e1 * qn
            u2 += e2 * qn
            v0 += e0 * vn
            v1 += e1 * vn
        nxt[0] += u0
        nxt[1] += u1
        nxt[2] += u2
        nxt[3] += v0
        nxt[4] += v1
    else:
        for m in range(qp.size):
            h0 = A0[m] + al * (B0[m] - A0[m])
            h1 = A1[m] + al * (B1[m] - A1[m])
            h2 = A2[m] + al * (B2[m] - A2[m])
            f = -(h0 * F0 + h1 * F1 + h2 * F2)
            qq = qp[m] + b1q[m] * f
            v = vp[m] + b1v[m] * f
            q[m] = qq
            qd[m] = v
            fm[m] = f
            dmp += two_zw[m] * v * v
            acc = f - two_zw[m] * v - omega2[m] * qq
            ra0 += (M0[m] + al * (N0[m] - M0[m])) * acc
            ra1 += (M1[m] + al * (N1[m] - M1[m])) * acc
            ra2 += (M2[m] + al * (N2[m] - M2[m])) * acc
            wx += h0 * v
            wy += h1 * v
            sl += (B2[m] - A2[m]) * qq
    res[0] += ra0
    res[1] += ra1
    res[2] += ra2
    res[3] += dmp
    res[o] += wx
    res[o + 1] += wy
    res[o + 2] += sl


@njit(cache=True, fastmath=True)
def _affine(A, x, B, f, d, out):
    """out = A x + B f + d (the wheel's state update; fastmath lets the short dot
    products be reassociated and vectorised instead of waiting on one accumulator)."""
    for i in range(out.size):
        acc = d[i]
        for j in range(x.size):
            acc += A[i, j] * x[j]
        for j in range(f.size):
            acc += B[i, j] * f[j]
        out[i] = acc


@njit(cache=True, fastmath=True)
def _drop_bank(q, qd, omega2, energy):
    """Set a bank of unit-mass oscillators to rest, its energy (J) booked as dissipated
    (energy[1]) when the energy account is kept."""
    if energy[11] > 0.0:
        e = 0.0
        for m in range(q.size):
            e += qd[m] * qd[m] + omega2[m] * q[m] * q[m]
        energy[1] += 0.5 * e
    q[:] = 0.0
    qd[:] = 0.0


@njit(cache=True)
def _loaded(pact, ib, s):
    """Whether the patch loads bank ib over the step between knot slots s and s + 1."""
    return pact[ib, s] != 0 or pact[ib, (s + 1) % 3] != 0


@njit(cache=True)
def _patch_weights(i, knot_m, circ, elem_start, elem_len, elem_nodes, h, wts, nside, wn, nodes):
    """The patch centred at knot i as weights on rail nodes: wn[c, t, d] on DOF d of node
    nodes[t] for direction c (zeroed and filled here); returns the node count. The
    weighting is summed on the element rows (a 2 mm patch spans at most two 16 mm
    elements, three nodes)."""
    w = np.empty((3, 12))
    nodes[:] = -1
    wn[:, :, :] = 0.0
    nn = 0
    for j in range(2 * nside + 1):
        s = ((i + j - nside) * knot_m) % circ
        e = np.searchsorted(elem_start, s, side="right") - 1
        if e < 0:
            e = 0
        if e >= elem_start.size:
            e = elem_start.size - 1
        xi = min(max((s - elem_start[e]) / elem_len[e], 0.0), 1.0)
        head_weights_nb(xi, elem_len[e], h, w)
        for side in range(2):
            node = elem_nodes[e, side]
            slot = -1
            for t in range(nn):
                if nodes[t] == node:
                    slot = t
            if slot < 0:
                slot = nn
                nodes[nn] = node
                nn += 1
            for c in range(3):
                for d in range(6):
                    wn[c, slot, d] += wts[j] * w[c, 6 * side + d]
    return nn


@njit(cache=True)
def patch_knot(i, knot_m, circ, elem_start, elem_len, elem_nodes, rail_shapes, h, wts, nside, out):
    """(3, nm) shape the contact patch sees centred at knot i: the point shapes at knots
    i - nside .. i + nside weighted with ``wts`` (:func:`_patch_weights`), so the shape
    costs one combination of rail rows instead of 2 nside + 1."""
    nodes = np.empty(4, np.int64)
    wn = np.empty((3, 4, 6))
    nn = _patch_weights(i, knot_m, circ, elem_start, elem_len, elem_nodes, h, wts, nside, wn, nodes)
    _combine_nodes(wn, nodes, nn, rail_shapes, out)


@njit(cache=True)
def residual_table(n_knots, knot_m, circ, elem_start, elem_len, elem_nodes, h, wts, nside, residual, node_pos, out):
    """The static flexibility of the modes above the basis's top (m/N) that the patch
    centred at each knot sees, out (n_knots, 3, 3): the patch's node weights through
    the basis's banded residual blocks (``residual[p, band + j]``: head node at arc
    order position p to the one j further on; ``node_pos``: a node's position)."""
    band = (residual.shape[1] - 1) // 2
    nh = residual.shape[0]
    nodes = np.empty(4, np.int64)
    wn = np.empty((3, 4, 6))
    for i in range(n_knots):
        nn = _patch_weights(i, knot_m, circ, elem_start, elem_len, elem_nodes, h, wts, nside, wn, nodes)
        o = out[i]
        o[:, :] = 0.0
        for t in range(nn):
            pa = node_pos[nodes[t]]
            for u in range(nn):
                j = (node_pos[nodes[u]] - pa + nh // 2) % nh - nh // 2
                if abs(j) > band:
                    continue
                R = residual[pa, band + j]
                for c in range(3):
                    for d in range(3):
                        acc = 0.0
                        for p in range(6):
                            wp = wn[c, t, p]
                            if wp == 0.0:
                                continue
                            for q in range(6):
                                acc += wp * R[p, q] * wn[d, u, q]
                        o[c, d] += acc


@njit(cache=True, fastmath=True)
def _combine_nodes(wn, nodes, nn, rail_shapes, out):
    """out[c] = sum over nodes t and dofs d of wn[c, t, d] rail_shapes[nodes[t], d].

    Up to four rows per pass over the modes: a point's vertical shape has 4 non-zero
    terms, the lateral and longitudinal 6 each (9 for a patch over three nodes); one
    pass per term read and wrote ``out`` every time: 4.4 us per knot at 1490 modes
    against 3.7 us (a knot every 7 steps per wheel). What remains is mostly reading the
    rows themselves, 12-18 of them from L2."""
    nm = out.shape[1]
    node = np.empty(18, np.int64)
    dof = np.empty(18, np.int64)
    wv = np.empty(18)
    for c in range(3):
        nk = 0
        for t in range(nn):
            for d in range(6):
                if wn[c, t, d] != 0.0:
                    node[nk] = nodes[t]
                    dof[nk] = d
                    wv[nk] = wn[c, t, d]
                    nk += 1
        oc = out[c]
        if nk == 0:
            for m in range(nm):
                oc[m] = 0.0
            continue
        for k0 in range(0, nk, 4):
            # rows beyond nk are the first one again with weight 0
            r0 = rail_shapes[node[k0], dof[k0]]
            w0 = wv[k0]
            r1 = r0
            r2 = r0
            r3 = r0
            w1 = 0.0
            w2 = 0.0
            w3 = 0.0
            if k0 + 1 < nk:
                r1 = rail_shapes[node[k0 + 1], dof[k0 + 1]]
                w1 = wv[k0 + 1]
            if k0 + 2 < nk:
                r2 = rail_shapes[node[k0 + 2], dof[k0 + 2]]
                w2 = wv[k0 + 2]
            if k0 + 3 < nk:
                r3 = rail_shapes[node[k0 + 3], dof[k0 + 3]]
                w3 = wv[k0 + 3]
            if k0 == 0:
                for m in range(nm):
                    oc[m] = w0 * r0[m] + w1 * r1[m] + w2 * r2[m] + w3 * r3[m]
            else:
                for m in range(nm):
                    oc[m] += w0 * r0[m] + w1 * r1[m] + w2 * r2[m] + w3 * r3[m]


@njit(cache=True)
def compliance_table(n_knots, knot_m, circ, elem_start, elem_len, elem_nodes, rail_shapes, h, wts, nside, b1q, b1v,
                     pc, rc, gq_tab, gv_tab):
    """The exact modes' instantaneous compliance (:func:`knot_compliance`, or the damped
    modes' :func:`solver_bridge.damped_kernel.knot_compliance_d` when ``pc`` or ``rc`` has columns)
    of the patch shape at every knot of the ring (gq_tab, gv_tab: (n_knots, 3, 3)); knot
    i and i + n_knots are the same place (the knots divide the ring evenly)."""
    shape = np.empty((3, rail_shapes.shape[2]))
    for i in range(n_knots):
        patch_knot(i, knot_m, circ, elem_start, elem_len, elem_nodes, rail_shapes, h, wts, nside, shape)
        if pc.shape[1] + rc.shape[1]:
            knot_compliance_d(shape, pc, rc, gq_tab[i], gv_tab[i])
        else:
            knot_compliance(shape, b1q, b1v, gq_tab[i], gv_tab[i], False)


@njit(cache=True)
def bank_of(arc, joints, circ):
    """Which side (0 or 1) of the joints the rail at an unwrapped arc is on: the count of
    joints passed since arc 0, modulo 2, so the two sides of every joint differ."""
    n = 0
    for j in range(joints.size):
        n += int(math.floor((arc - joints[j]) / circ))
    return n % 2


@njit(cache=True)
def _lumped_raw(i, k, knot_m, circ, praw, pbank, pws, pwp, pnear, ltab, pitch, joints, coh, ramp_m):
    """The lumped point shapes at knot i into their ring's slot of i, with the side
    (0/1) of the joints that point is on and its weights on the shared bank (pws) and
    on its side's own bank (pwp). Near a joint the receptance is split between the
    shared states (weight sqrt(r)) and the side's own (sqrt(1 - r)) with r going from
    the cluster's coherence across the joint, |coh|, at the joint to 1 at ``ramp_m``
    from it, so two points across a joint keep coh of their cross-receptance and any
    point keeps its whole point receptance (a negative coherence flips the shared
    shape on side 1). The table is interpolated only between samples on the point's
    side (the shapes on the two sides of a joint are unrelated)."""
    arc = i * knot_m
    b = bank_of(arc, joints, circ)
    sl = i % praw.shape[1]
    pbank[k, sl] = b
    dist = 1e300
    for j in range(joints.size):
        d = abs(((arc - joints[j] + 0.5 * circ) % circ) - 0.5 * circ)
        dist = min(dist, d)
    t = min(dist / ramp_m, 1.0) if ramp_m > 0.0 else 1.0
    pnear[k, sl] = 1 if t < 1.0 else 0
    for p in range(coh.size):
        c = coh[p]
        if t < 1.0:
            r = abs(c) + (1.0 - abs(c)) * t
            ws = math.sqrt(r)
            pwp[k, sl, p] = math.sqrt(max(1.0 - r, 0.0))
        else:
            ws = 1.0
            pwp[k, sl, p] = 0.0
        pws[k, sl, p] = -ws if (b == 1 and c < 0.0) else ws
    x = arc / pitch
    i0 = int(math.floor(x))
    a = x - i0
    if bank_of(i0 * pitch, joints, circ) != b:
        a = 1.0
    elif bank_of((i0 + 1) * pitch, joints, circ) != b:
        a = 0.0
    n = ltab.shape[0]
    r0i = i0 % n
    r1i = (i0 + 1) % n
    out = praw[k, sl]
    for c3 in range(3):
        r0 = ltab[r0i, c3]
        r1 = ltab[r1i, c3]
        o = out[c3]
        for m in range(o.size):
            o[m] = r0[m] + a * (r1[m] - r0[m])


@njit(cache=True)
def _lumped_knot(k, centre, sl, nside, wts, praw, pbank, pws, pwp, pnear, pknots, pact, psens, mtab, knot_m, circ, pitch):
    """Wheel k's three banks' patch shapes at knot ``centre`` into ring slot ``sl``:
    bank 3k the shared states (every point, weighted by pws), 3k + 1 + b side b's own
    (its points only, by pwp); pact flags a bank the patch loads. The sensor reads each
    bank through the readout at the knot, scaled by the knot's own weights."""
    nr = praw.shape[1]
    rc = centre % nr
    for bb in range(3):
        ib = 3 * k + bb
        o = pknots[ib, sl]
        o[:, :] = 0.0
        any_pt = 0
        for j in range(2 * nside + 1):
            r = (centre + j - nside) % nr
            if bb > 0 and pbank[k, r] != bb - 1:
                continue
            if bb > 0 and pnear[k, r] == 0:
                continue  # off the joints a side's own states carry nothing
            wv = pws[k, r] if bb == 0 else pwp[k, r]
            any_pt = 1
            w = wts[j]
            raw = praw[k, r]
            for c in range(3):
                oc = o[c]
                rr = raw[c]
                for m in range(oc.size):
                    oc[m] += w * wv[m] * rr[m]
        pact[ib, sl] = any_pt
        if bb == 0:
            ps0 = psens[3 * k, sl]
            _table_at(mtab, centre * knot_m, circ, pitch, ps0)
            wc = pws[k, rc]
            if pnear[k, rc]:
                # the private banks' readout from the unscaled one, before the shared scaling
                for b2 in range(1, 3):
                    ps2 = psens[3 * k + b2, sl]
                    wp2 = pwp[k, rc]
                    for c in range(3):
                        for m in range(ps2.shape[1]):
                            ps2[c, m] = ps0[c, m] * wp2[m]
            else:
                psens[3 * k + 1, sl, :, :] = 0.0
                psens[3 * k + 2, sl, :, :] = 0.0
            for c in range(3):
                for m in range(ps0.shape[1]):
                    ps0[c, m] *= wc[m]


@njit(cache=True)
def init_knots(k, i0, knot_m, circ, elem_start, elem_len, elem_nodes, rail_shapes, head_h, praw, pbank, pws, pwp, pnear,
               ltab, pitch, wts, nside, knots, pknots, pact, psens, mtab, joints, coh, ramp_m):
    """Knot rings of wheel k standing between knots i0 (slot 0) and i0 + 1 (slot 1)."""
    for sl in range(2):
        patch_knot(i0 + sl, knot_m, circ, elem_start, elem_len, elem_nodes, rail_shapes, head_h, wts, nside,
                   knots[k, sl])
    if praw.shape[3]:
        for i in range(i0 - nside, i0 + nside + 2):
            _lumped_raw(i, k, knot_m, circ, praw, pbank, pws, pwp, pnear, ltab, pitch, joints, coh, ramp_m)
        for sl in range(2):
            _lumped_knot(k, i0 + sl, sl, nside, wts, praw, pbank, pws, pwp, pnear, pknots, pact, psens, mtab, knot_m, circ,
                         pitch)


@njit(cache=True)
def _pass_knots(k, circ, knot_m, s_arc, knot_idx, knots, slot, gq_a, gq_b, gv_a, gv_b,
                elem_start, elem_len, elem_nodes, rail_shapes, head_h, gq_tab, gv_tab,
                pknots, psens, ltab, mtab, pitch, pb1q, pb1v, praw, wts, nside, pbank, pact, joints, pws, pwp, pnear,
                coh, ramp_m):
    """Wheel k has passed one or more knots (its arc was advanced by the caller, who
    calls this only then, so the step's hot path does not marshal these arguments):
    rotate its ring of three knot shapes (the slot left behind still holds the shape the step being finished uses),
    the exact modes' and the lumped oscillators' alike. A knot's shape is the point
    shapes averaged over the contact patch (``wts`` over +-nside knots): the patch
    cannot follow a kink of the rail (a joint) more sharply than its own length, and
    without it the joint impacts grow as the knots get finer. The exact modes'
    compliance at the knot comes from the ring's table (:func:`compliance_table`)."""
    while s_arc[k] >= (knot_idx[k] + 1) * knot_m:
        knot_idx[k] += 1
        slot[k] = (slot[k] + 1) % 3
        gq_a[k, :, :] = gq_b[k, :, :]
        gv_a[k, :, :] = gv_b[k, :, :]
        nxt = knot_idx[k] + 1
        ns = (slot[k] + 1) % 3
        patch_knot(nxt, knot_m, circ, elem_start, elem_len, elem_nodes, rail_shapes, head_h, wts, nside, knots[k, ns])
        it = nxt % gq_tab.shape[0]
        gq_b[k, :, :] = gq_tab[it]
        gv_b[k, :, :] = gv_tab[it]
        if pb1q.size:
            _lumped_raw(nxt + nside, k, knot_m, circ, praw, pbank, pws, pwp, pnear, ltab, pitch, joints, coh, ramp_m)
            _lumped_knot(k, nxt, ns, nside, wts, praw, pbank, pws, pwp, pnear, pknots, pact, psens, mtab, knot_m, circ, pitch)
            for b in range(3):
                if pact[3 * k + b, ns]:
                    knot_compliance(pknots[3 * k + b, ns], pb1q, pb1v, gq_b[k], gv_b[k], True)


# fast-math without the no-NaN/no-Inf assumptions: the inlined modal pass is only
# vectorised with reassociation, and a NaN must still show as one
@njit(cache=True, fastmath={"reassoc", "contract", "nsz", "arcp"})
def advance(
    n_out, sub, dt, v, circ, knot_m,
    # track
    p11, p12, p21, p22, b0q, b0v, b1q, b1v, omega2, two_zw,
    q, qd, fm,
    # the damped modes' pair and real-pole tables (solver_bridge.damped_kernel; no columns:
    # the diagonal track), their columns in the kept modes' coordinates and the whole
    # damping matrix (for the energy account)
    pc, rc, cols, dmat,
    elem_start, elem_len, elem_nodes, rail_shapes, head_h, sensor_shape,
    # wheels (stacked over k = 0, 1)
    s_arc, knot_idx, knots, slot, gq_a, gq_b, gv_a, gv_b,
    Ad, Bw0, Bw1, Bd, X, F, Wc, Oa, Ob, Od, Cz, dvec,
    c_h, f11, f22, f23, spin, mu, psi, d0ref, rough, rough_dt,  # psi: (n_wheels, steps) AoA, rad; spin: 1/m
    # lumped oscillators above the split (solver_bridge.lumping), per wheel; P may be 0
    pp11, pp12, pp21, pp22, pb0q, pb0v, pb1q, pb1v, pomega2, ptwo_zw,
    pq, pqd, pfm, pknots, psens, ltab, mtab, pitch,
    # the exact modes' compliance at every knot; the lumped point shapes in rings of
    # 2 nside + 1; the patch weights
    gq_tab, gv_tab, praw, wts, nside,
    # the modes above the basis's top as a static compliance at every knot (m/N; (0, 3, 3):
    # none), in series with the contact (residual_table)
    rq_tab,
    # lumped banks (3 per wheel: shared, side 0's, side 1's): the side of each raw point,
    # each bank's activity per slot, whether its states are frozen (it was out of the
    # patch), the joints' arcs on the ring, the raw points' bank weights, each
    # oscillator's coherence across a joint and the length over which it applies
    pbank, pact, pfrozen, joints, pws, pwp, pnear, coh, ramp_m,
    # the contact solve's memory, carried from block to block: each contact's inverse
    # Jacobian (nw, 3, 3; zeros: build one) and its force one and two steps back (nw, 3)
    Jinv, Fprev, Fprev2,
    # outputs
    out_f, out_wacc, out_abacc, out_wcacc, out_arc, out_rail, out_delta,
    energy,
):
    """Advance ``n_out`` output samples of ``sub`` steps each; returns the step count.

    With columns in ``pc`` or ``rc`` the track is the damped modes (q, qd, fm are then the
    columns' x, v, f; solver_bridge.damped_kernel) and the per-mode arrays are not used.

    The track state enters and leaves as (q, qd, fm) at the end of a step. Inside, one
    predict pass starts the first step, then every step is the contact solve followed
    by one fused pass (:func:`_fused`) that ends it and predicts the next; the last step
    ends with a separate update pass that writes (q, qd, fm) back. ``knots`` (wheel,
    3 slots, 3, nm) is each wheel's ring of knot shapes, ``slot`` the slot of the knot
    behind it. ``energy`` (12 + n_wheels): the energy account (0, 1: energy in and out,
    J; 4-10 its scratch; 11: 1 to keep it), the contact solver's mean iterations (2) and
    Jacobian rebuilds (3) per solve in this call, and (12 + k) wheel k's count of
    contact solves that stopped at MAX_CONTACT_ITER without meeting the tolerance
    (accumulated over calls). ``Jinv``, ``Fprev`` and ``Fprev2`` are updated in place, so
    a run cut into blocks of any size gives the same samples, bit for bit."""
    nm = q.size
    nw = X.shape[0]
    nx = X.shape[1]
    nd = nx // 2
    qp = np.empty(nm)
    vp = np.empty(nm)
    phi = np.empty((3 * nw, nm))
    ur = np.zeros((nw, 3))
    vr = np.zeros((nw, 3))
    acc5 = np.empty(5)
    res = np.zeros(20)
    work = np.zeros((10, 3))
    Fn = F.copy()  # the force at the start of the step (the residual flexibility's rate)
    nrq = rq_tab.shape[0]
    Rk = np.zeros((nw, 3, 3))  # the residual flexibility at each contact this step
    Rs = np.zeros((nw, 3, 3))  # and its change per metre of arc
    Xp = np.empty((nw, nx))
    dp = np.empty(3)
    wp = np.empty(3)
    Hq = np.empty((3, 3))
    Hv = np.empty((3, 3))
    acc9 = np.empty(9)
    # the wheel's own instantaneous compliance at the contact (constant): W^T B1
    Hwq = np.zeros((3, 3))
    Hwv = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for l in range(nd):
                Hwq[i, j] += Wc[l, i] * Bw1[l, j]
                Hwv[i, j] += Wc[l, i] * Bw1[nd + l, j]
    al = np.empty(nw)
    al_next = np.empty(nw)
    slot_now = np.empty(nw, np.int64)
    arc_now = np.empty(nw)
    vrc = np.zeros((nw, 2))
    slope = np.zeros(nw)
    step = 0
    n_steps = n_out * sub
    # the first step: move, then predict from (q, qd, fm)
    for k in range(nw):
        s_arc[k] += v * dt
        if s_arc[k] >= (knot_idx[k] + 1) * knot_m:
            _pass_knots(k, circ, knot_m, s_arc, knot_idx, knots, slot, gq_a, gq_b, gv_a, gv_b,
                        elem_start, elem_len, elem_nodes, rail_shapes, head_h, gq_tab, gv_tab,
                        pknots, psens, ltab, mtab, pitch, pb1q, pb1v, praw, wts, nside, pbank, pact, joints, pws, pwp,
                        pnear, coh, ramp_m)
        al[k] = (s_arc[k] - knot_idx[k] * knot_m) / knot_m
    coupled = pc.shape[1] + rc.shape[1] > 0
    xs = np.empty(nm if coupled else 0)
    vs = np.empty(nm if coupled else 0)
    fs = np.empty(nm)  # the modal forces or the columns' forces (scratch of the track pass)
    accs = np.empty(nm if coupled else 0)
    scratch = np.empty(cols.shape[0] if coupled else 0)
    if coupled:
        predict_d(q, fm, pc, rc, qp, vp)
        k_first = 0
    else:
        _pass1(q, qd, fm, p11, p12, p21, p22, b0q, b0v, qp, vp, knots[0, slot[0]], knots[0, (slot[0] + 1) % 3], al[0],
               phi[0:3], acc5)
        ur[0, 0] = acc5[0]
        ur[0, 1] = acc5[1]
        ur[0, 2] = acc5[2]
        vr[0, 0] = acc5[3]
        vr[0, 1] = acc5[4]
        k_first = 1
    for k in range(k_first, nw):
        _pass1b(qp, vp, knots[k, slot[k]], knots[k, (slot[k] + 1) % 3], al[k], phi[3 * k:3 * k + 3], acc5)
        ur[k, 0] = acc5[0]
        ur[k, 1] = acc5[1]
        ur[k, 2] = acc5[2]
        vr[k, 0] = acc5[3]
        vr[k, 1] = acc5[4]
    npm = pb1q.size
    nbk = 3 * nw if npm else 0
    pqp = np.empty((nbk, npm))
    pvp = np.empty((nbk, npm))
    nxt = np.zeros(5)
    if npm:
        pph = np.empty((3, npm))  # scratch: the interpolated shapes _pass1 also writes
        for k in range(nw):
            for b in range(3):
                ib = 3 * k + b
                if _loaded(pact, ib, slot[k]):
                    if pfrozen[ib]:
                        _drop_bank(pq[ib], pqd[ib], pomega2, energy)
                        pfm[ib, :] = 0.0
                        pfrozen[ib] = 0
                    _pass1(pq[ib], pqd[ib], pfm[ib], pp11, pp12, pp21, pp22, pb0q, pb0v, pqp[ib], pvp[ib],
                           pknots[ib, slot[k]], pknots[ib, (slot[k] + 1) % 3], al[k], pph, nxt)
                    ur[k, 0] += nxt[0]
                    ur[k, 1] += nxt[1]
                    ur[k, 2] += nxt[2]
                    vr[k, 0] += nxt[3]
                    vr[k, 1] += nxt[4]
                else:
                    pqp[ib, :] = pq[ib]
                    pvp[ib, :] = pqd[ib]
                    pfrozen[ib] = 1
    for o in range(n_out):
        for ss in range(sub):
            # contacts at the end of this step
            for k in range(nw):
                _affine(Ad, X[k], Bw0, F[k], Bd, Xp[k])
                for c in range(3):
                    uw = 0.0
                    vw = 0.0
                    for j in range(nd):
                        uw += Wc[j, c] * Xp[k, j]
                        vw += Wc[j, c] * Xp[k, nd + j]
                    dp[c] = uw - ur[k, c]
                    wp[c] = vw - vr[k, c]
                a = al[k]
                for i in range(3):
                    for j in range(3):
                        gqa = gq_a[k, i, j] + a * (gq_b[k, i, j] - gq_a[k, i, j])
                        gva = gv_a[k, i, j] + a * (gv_b[k, i, j] - gv_a[k, i, j])
                        Hq[i, j] = Hwq[i, j] + gqa
                        Hv[i, j] = Hwv[i, j] + gva
                Fk = F[k]
                if nrq:
                    # the residual flexibility: displacement -R F at the contact, and over the
                    # step (the force linear in it, as the first-order hold has it) the
                    # material velocity -R (F - F_n) / dt
                    i0 = knot_idx[k] % nrq
                    i1 = (knot_idx[k] + 1) % nrq
                    for i in range(3):
                        for j in range(3):
                            r0 = rq_tab[i0, i, j]
                            r1 = rq_tab[i1, i, j]
                            Rk[k, i, j] = r0 + a * (r1 - r0)
                            Rs[k, i, j] = (r1 - r0) / knot_m
                            Hq[i, j] += Rk[k, i, j]
                            Hv[i, j] += Rk[k, i, j] / dt
                    for i in range(3):
                        acc = 0.0
                        for j in range(3):
                            acc += Rk[k, i, j] * Fk[j]
                        wp[i] -= acc / dt
                for i in range(3):
                    Fn[k, i] = Fk[i]
                for i in range(3):  # start from the force extrapolated from the last two steps
                    fo = Fk[i]
                    Fk[i] = 3.0 * fo - 3.0 * Fprev[k, i] + Fprev2[k, i]
                    Fprev2[k, i] = Fprev[k, i]
                    Fprev[k, i] = fo
                unconv = work[9, 0]
                delta = solve_contact_chord(Fk, dp, wp, Hq, Hv, rough[k, step], c_h, f11, f22, f23, spin, mu,
                                            psi[k, step], v, d0ref, work, Jinv[k], MAX_CONTACT_ITER)
                if work[9, 0] > unconv:
                    energy[12 + k] += 1.0  # this wheel's contact solve stopped unconverged
                out_delta[k, o] = delta
                for i in range(nx):
                    acc = Xp[k, i]
                    for j in range(3):
                        acc += Bw1[i, j] * Fk[j]
                    X[k, i] = acc
                # wheel material velocity at the contact, for the creep dissipation
                sx = 0.0
                sy = 0.0
                for j in range(nd):
                    sx += Wc[j, 0] * X[k, nd + j]
                    sy += Wc[j, 1] * X[k, nd + j]
                energy[4 + k] = sx
                energy[6 + k] = sy
            # end the step (and predict the next one)
            for k in range(nw):
                slot_now[k] = slot[k]
                arc_now[k] = s_arc[k]
            last = step == n_steps - 1
            if not last:
                for k in range(nw):
                    s_arc[k] += v * dt
                    if s_arc[k] >= (knot_idx[k] + 1) * knot_m:
                        _pass_knots(k, circ, knot_m, s_arc, knot_idx, knots, slot, gq_a, gq_b, gv_a, gv_b,
                                    elem_start, elem_len, elem_nodes, rail_shapes, head_h, gq_tab, gv_tab,
                                    pknots, psens, ltab, mtab, pitch, pb1q, pb1v, praw, wts, nside, pbank, pact,
                                    joints, pws, pwp, pnear, coh, ramp_m)
                    al_next[k] = (s_arc[k] - knot_idx[k] * knot_m) / knot_m
                k1 = 1 if nw > 1 else 0
                if energy[11] > 0.0 and coupled:
                    _energy_rates_d(qp, vp, pc, rc, knots, slot_now, al, F, res, cols, dmat, phi, xs, vs, fs, accs,
                                    scratch)
                elif energy[11] > 0.0:
                    _energy_rates(qp, vp, b1q, b1v, two_zw, knots[0, slot_now[0]], knots[0, (slot_now[0] + 1) % 3], al[0],
                                  knots[k1, slot_now[k1]], knots[k1, (slot_now[k1] + 1) % 3], al[k1] if nw > 1 else 0.0,
                                  F, res)
                else:
                    for i in range(3, 10):
                        res[i] = 0.0
                if coupled:
                    fused_d(qp, vp, pc, rc, sensor_shape,
                            knots[0, slot_now[0]], knots[0, (slot_now[0] + 1) % 3], al[0],
                            knots[k1, slot_now[k1]], knots[k1, (slot_now[k1] + 1) % 3], al[k1] if nw > 1 else 0.0,
                            knots[0, slot[0]], knots[0, (slot[0] + 1) % 3], al_next[0],
                            knots[k1, slot[k1]], knots[k1, (slot[k1] + 1) % 3], al_next[k1] if nw > 1 else 0.0,
                            F, res, fs)
                else:
                    _fused(qp, vp, p11, p12, p21, p22, b0q, b0v, b1q, b1v, two_zw, omega2, sensor_shape,
                           knots[0, slot_now[0]], knots[0, (slot_now[0] + 1) % 3], al[0],
                           knots[k1, slot_now[k1]], knots[k1, (slot_now[k1] + 1) % 3], al[k1] if nw > 1 else 0.0,
                           knots[0, slot[0]], knots[0, (slot[0] + 1) % 3], al_next[0],
                           knots[k1, slot[k1]], knots[k1, (slot[k1] + 1) % 3], al_next[k1] if nw > 1 else 0.0,
                           F, res, fs)
                for k in range(nw if npm else 0):
                    for b in range(3):
                        ib = 3 * k + b
                        now = _loaded(pact, ib, slot_now[k])
                        if not now and not _loaded(pact, ib, slot[k]):
                            pfrozen[ib] = 1  # out of the patch: its states wait, unchanged
                            continue
                        if not now and pfrozen[ib]:
                            # the patch reaches this bank's rail at the next step: the rail there
                            # starts at rest (what it held is dissipated, not carried over)
                            _drop_bank(pqp[ib], pvp[ib], pomega2, energy)
                            pfrozen[ib] = 0
                        for i in range(5):
                            nxt[i] = 0.0
                        _pseudo_step(pqp[ib], pvp[ib], pp11, pp12, pp21, pp22, pb0q, pb0v, pb1q, pb1v, ptwo_zw,
                                     pomega2, F[k, 0], F[k, 1], F[k, 2],
                                     pknots[ib, slot_now[k]], pknots[ib, (slot_now[k] + 1) % 3],
                                     psens[ib, slot_now[k]], psens[ib, (slot_now[k] + 1) % 3], al[k],
                                     pknots[ib, slot[k]], pknots[ib, (slot[k] + 1) % 3], al_next[k],
                                     True, pq[ib], pqd[ib], pfm[ib], res, 4 + 3 * k, nxt)
                        for i in range(5):
                            res[10 + 5 * k + i] += nxt[i]
                out_rail[o, 0] = res[0]
                out_rail[o, 1] = res[1]
                out_rail[o, 2] = res[2]
                dtrack = res[3]
                for k in range(nw):
                    vrc[k, 0] = res[4 + 3 * k]
                    vrc[k, 1] = res[5 + 3 * k]
                    slope[k] = res[6 + 3 * k]
            else:
                for k in range(nw):
                    A = knots[k, slot_now[k]]
                    B = knots[k, (slot_now[k] + 1) % 3]
                    for c in range(3):
                        for m in range(nm):
                            phi[3 * k + c, m] = A[c, m] + al[k] * (B[c, m] - A[c, m])
                if coupled:
                    end_states_d(phi, F, qp, vp, pc, rc, q, qd, fm, accs)
                    for c in range(3):
                        out_rail[o, c] = np.dot(sensor_shape[c], accs)
                    dtrack = damping_power_d(cols, dmat, qd, scratch) if energy[11] > 0.0 else 0.0
                else:
                    dtrack = _update_sensor(phi, F, qp, vp, b1q, b1v, two_zw, omega2, sensor_shape, fm, q, qd, out_rail,
                                            o)
                for k in range(nw):
                    A = knots[k, slot_now[k]]
                    B = knots[k, (slot_now[k] + 1) % 3]
                    a0 = 0.0
                    a1 = 0.0
                    a2 = 0.0
                    for m in range(nm):
                        a0 += phi[3 * k, m] * qd[m]
                        a1 += phi[3 * k + 1, m] * qd[m]
                        a2 += (B[2, m] - A[2, m]) * q[m]
                    vrc[k, 0] = a0
                    vrc[k, 1] = a1
                    slope[k] = a2
                for k in range(nw if npm else 0):
                    for b in range(3):
                        ib = 3 * k + b
                        if not _loaded(pact, ib, slot_now[k]):
                            pq[ib, :] = pqp[ib]
                            pqd[ib, :] = pvp[ib]
                            pfm[ib, :] = 0.0
                            pfrozen[ib] = 1
                            continue
                        for i in range(10):
                            res[i] = 0.0
                        _pseudo_step(pqp[ib], pvp[ib], pp11, pp12, pp21, pp22, pb0q, pb0v, pb1q, pb1v, ptwo_zw,
                                     pomega2, F[k, 0], F[k, 1], F[k, 2],
                                     pknots[ib, slot_now[k]], pknots[ib, (slot_now[k] + 1) % 3],
                                     psens[ib, slot_now[k]], psens[ib, (slot_now[k] + 1) % 3], al[k],
                                     pknots[ib, slot_now[k]], pknots[ib, (slot_now[k] + 1) % 3], al[k],
                                     False, pq[ib], pqd[ib], pfm[ib], res, 4, nxt)
                        out_rail[o, 0] += res[0]
                        out_rail[o, 1] += res[1]
                        out_rail[o, 2] += res[2]
                        dtrack += res[3]
                        vrc[k, 0] += res[4]
                        vrc[k, 1] += res[5]
                        slope[k] += res[6]
            # energy bookkeeping (rates at the end of the step, trapezoid in time)
            p_in = 0.0
            d_w = 0.0
            d_creep = 0.0
            for k in range(nw if energy[11] > 0.0 else 0):
                # the residual flexibility: its material rate at the contact, -R dF/dt (the
                # creep slips over it), and the power its change along the rail (R') puts in:
                # the Hertz spring sees the surface's whole rate (-v R'F in z), the creep only
                # the material one, and 1/2 F^T R F is stored, so the cross terms of z with
                # x, y cancel and p = v/2 (F_t^T R'_tt F_t - R'_zz F_z^2)
                rvx = 0.0
                rvy = 0.0
                par = 0.0
                for j in range(3 if nrq else 0):
                    rvx -= Rk[k, 0, j] * (F[k, j] - Fn[k, j]) / dt
                    rvy -= Rk[k, 1, j] * (F[k, j] - Fn[k, j]) / dt
                if nrq:
                    for i in range(2):
                        for j in range(2):
                            par += 0.5 * v * F[k, i] * Rs[k, i, j] * F[k, j]
                    par -= 0.5 * v * Rs[k, 2, 2] * F[k, 2] * F[k, 2]
                slipx = energy[4 + k] - vrc[k, 0] - rvx
                slipy = energy[6 + k] - vrc[k, 1] - rvy + v * psi[k, step]
                p_in += par
                d_creep -= F[k, 0] * slipx + F[k, 1] * slipy
                pz = 0.0
                for j in range(nd):
                    pz += dvec[j] * X[k, nd + j]
                    cz = 0.0
                    for l in range(nd):
                        cz += Cz[j, l] * X[k, nd + l]
                    d_w += X[k, nd + j] * cz
                p_in += pz + F[k, 2] * (v * slope[k] / knot_m + rough_dt[k, step]) - F[k, 1] * v * psi[k, step]
            rate_in = p_in
            rate_out = dtrack + d_w + d_creep
            if energy[8] != 0.0 and energy[11] > 0.0:  # trapezoid from the previous step
                energy[0] += 0.5 * dt * (rate_in + energy[9])
                energy[1] += 0.5 * dt * (rate_out + energy[10])
            energy[8] = 1.0
            energy[9] = rate_in
            energy[10] = rate_out
            if not last:
                for k in range(nw):
                    al[k] = al_next[k]
                    ur[k, 0] = res[10 + 5 * k]
                    ur[k, 1] = res[11 + 5 * k]
                    ur[k, 2] = res[12 + 5 * k]
                    vr[k, 0] = res[13 + 5 * k]
                    vr[k, 1] = res[14 + 5 * k]
            step += 1
        # outputs at the end of the sample (the rail sensor was written by the pass)
        for k in range(nw):
            for c in range(3):
                out_f[k, o, c] = F[k, c]
            # accelerations of the axle box, wheel centre and wheel sensor point
            _affine(Oa, X[k], Ob, F[k], Od, acc9)
            for c in range(3):
                out_abacc[k, o, c] = acc9[c]
                out_wcacc[k, o, c] = acc9[3 + c]
                out_wacc[k, o, c] = acc9[6 + c]
            out_arc[k, o] = arc_now[k]
    energy[2] = work[8, 1] / max(work[8, 0], 1.0)  # mean iterations per contact solve
    energy[3] = work[8, 2] / max(work[8, 0], 1.0)  # Jacobian rebuilds per contact solve
    return step
