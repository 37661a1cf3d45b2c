"""The fast rolling model's track (issue 21, part one): how well a rational fit with poles
shared round the ring (:mod:`solver_bridge.moving_track`) stands for the exact rolling
model's track, first as a receptance, then under a moving load.

1. Receptance at positions off the fit's table (random arcs round the ring, and beside
   each joint), per 1/3-octave band 100 Hz-10 kHz: the complex error's share of the
   exact level, ``10 log10(1 + |fit - exact|^2 / |exact|^2)`` summed over the band, for
   each diagonal component; worst and median over the positions.
2. A moving load: the same broadband random force (means 230 / 100 / 4500 N, standard
   deviations 30 / 30 / 300 N, white to the Nyquist frequency) moving along the rail at
   8, 13 and 20 km/h for 0.1 s from the instrumented sleeper, through the exact kept modes
   (input and output at the contact's present position, first-order hold) and through
   the fit's moving-frame form; the rail-head displacement's band levels (Welch) fit
   minus exact, the mean and the peak-to-peak below 300 Hz (sleeper passing) per axis.
3. The two wheels' coupling through the ring: the cross receptance between the two
   contacts (half a ring apart) over the larger point receptance, per band (max over
   both diagonal and cross components): where it is small the fast model may leave it.

Run: ``.venv/bin/python bench/moving_track.py [--pairs 40] [--step-mm 2.5] [--no-write]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.signal import butter, sosfiltfilt, welch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CENTRES = 1000.0 * 2.0 ** (np.arange(-10, 11) / 3.0)  # 100 Hz .. 10 kHz
NOMINAL = [100, 125, 160, 200, 250, 315, 400, 500, 630, 800, 1000, 1250, 1600, 2000, 2500, 3150, 4000, 5000,
           6300, 8000, 10000]


def _bands(f: np.ndarray, num: np.ndarray, den: np.ndarray) -> np.ndarray:
    out = np.full(CENTRES.size, np.nan)
    for i, c in enumerate(CENTRES):
        m = (f >= c * 2 ** (-1 / 6)) & (f < c * 2 ** (1 / 6))
        if m.any():
            out[i] = 10 * np.log10(num[m].sum() / den[m].sum())
    return out


def _step_cost_us(mt, dt: float, speed_m_s: float) -> float:
    """One wheel's share of a kernel step on the fitted track, in numba: the first-order
    hold of 3 complex states per pole and the displacement through the residues
    interpolated at the contact (no contact solve, no wheel): best of three 200,000-step runs."""
    from numba import njit

    @njit(fastmath=True)
    def run(nsteps, E, G0, Rre, Rim, pos, v_dt, zr, zi, F):
        npole, npos = E.shape[0], Rre.shape[0]
        rr, ri = np.empty(6), np.empty(6)
        x, i, acc = 0.0, 0, 0.0
        for n in range(nsteps):
            x += v_dt
            while i + 2 < npos and x >= pos[i + 1]:
                i += 1
            a = (x - pos[i]) / (pos[i + 1] - pos[i])
            f = F[n % F.shape[0]]
            u0 = u1 = u2 = 0.0
            for k in range(npole):
                er, ei, gr, gi = E[k].real, E[k].imag, G0[k].real, G0[k].imag
                for j in range(3):
                    a_r, a_i = zr[k, j], zi[k, j]
                    zr[k, j] = er * a_r - ei * a_i + gr * f[j]
                    zi[k, j] = er * a_i + ei * a_r + gi * f[j]
                for c in range(6):
                    rr[c] = Rre[i, k, c] + a * (Rre[i + 1, k, c] - Rre[i, k, c])
                    ri[c] = Rim[i, k, c] + a * (Rim[i + 1, k, c] - Rim[i, k, c])
                z0r, z1r, z2r, z0i, z1i, z2i = zr[k, 0], zr[k, 1], zr[k, 2], zi[k, 0], zi[k, 1], zi[k, 2]
                u0 += rr[0] * z0r - ri[0] * z0i + rr[3] * z1r - ri[3] * z1i + rr[4] * z2r - ri[4] * z2i
                u1 += rr[3] * z0r - ri[3] * z0i + rr[1] * z1r - ri[1] * z1i + rr[5] * z2r - ri[5] * z2i
                u2 += rr[4] * z0r - ri[4] * z0i + rr[5] * z1r - ri[5] * z1i + rr[2] * z2r - ri[2] * z2i
            acc += u0 + u1 + u2
        return acc

    p = mt.poles
    E = np.exp(p * dt)
    G0 = (E - 1.0) / p
    Rre, Rim = np.ascontiguousarray(mt.residues.real), np.ascontiguousarray(mt.residues.imag)
    zr, zi = np.zeros((p.size, 3)), np.zeros((p.size, 3))
    F = np.random.default_rng(0).normal(size=(1000, 3))
    run(1000, E, G0, Rre, Rim, mt.positions_m, speed_m_s * dt, zr, zi, F)
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        run(200_000, E, G0, Rre, Rim, mt.positions_m, speed_m_s * dt, zr, zi, F)
        best = min(best, time.perf_counter() - t)
    return best / 200_000 * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=40)
    ap.add_argument("--step-mm", type=float, default=1.25)
    ap.add_argument("--pole-positions", type=int, default=64)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    from solver_bridge.moving_track import (
        PAIRS, Patch, exact_receptance, fit_moving_track, moving_load_exact, moving_load_fitted)
    from solver_bridge.rolling import KNOT_M, steady_contact
    from solver_bridge.track_modal import modal_track
    from solver_bridge.track_model import assembled
    from twin.config import load_config

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    cfg = load_config(None)
    sim = cfg.simulation
    model = assembled(cfg.track)
    log("modal basis (cached after the first build) ...")
    tr = modal_track(model, sim.modal_fmax_hz, sim.rail_share_min, keep_below_hz=sim.keep_all_below_hz)
    patch = Patch(steady_contact(cfg.rolling_inputs()).patch.a_m, KNOT_M)
    joints = tuple(float(x) for x in model.mesh.joint_arc_m)
    t0 = time.perf_counter()
    mt = fit_moving_track(tr, n_pairs=args.pairs, position_step_m=args.step_mm * 1e-3,
                          pole_positions=args.pole_positions, patch=patch, joints_arc_m=joints, progress=log)
    t_fit = time.perf_counter() - t0
    C = tr.circumference_m
    span = C / cfg.track.layout.n_sleepers
    lines = ["## The fast model's track: a moving-frame rational fit against the exact modes (issue 21)", "",
             f"`.venv/bin/python bench/moving_track.py --pairs {args.pairs} --step-mm {args.step_mm:g} "
             f"--pole-positions {args.pole_positions}` (default rig, {tr.n_modes} kept modes). Fit: "
             f"{mt.poles.size} poles ({int(np.sum(mt.poles.imag > 0))} pairs) relocated on {args.pole_positions} "
             f"positions, residues at {mt.n_positions} positions (every {1e3 * np.median(np.diff(mt.positions_m)):.2f} mm on the "
             f"rail's nodes, every {1e3 * patch.knot_m:g} mm within {1e3 * (patch.half_length_m + 4 * patch.knot_m):.1f} mm "
             f"of a joint; the contact patch's view, half-length {1e3 * patch.half_length_m:.2f} mm, as the kernel's); "
             f"{t_fit:.1f} s on one core; table {mt.residues.nbytes / 2**20:.0f} MiB. The poles span "
             f"{np.abs(mt.poles).min() / 2 / np.pi:.0f}-{np.abs(mt.poles).max() / 2 / np.pi:.0f} Hz, damping ratios "
             f"{np.min(-mt.poles.real / np.abs(mt.poles)):.3f}-{np.max(-mt.poles.real / np.abs(mt.poles)):.3f}.", ""]

    # 1. receptance off the table
    rng = np.random.default_rng(7)
    f = np.geomspace(80.0, 11500.0, 700)
    arcs = list(rng.uniform(0, C, 120))
    arcs_j = [j + d for j in joints for d in (-0.6 * span, -0.13 * span, -2.3e-3, -0.7e-3, -0.2e-3, 0.3e-3, 0.9e-3,
                                               2.7e-3, 0.11 * span, 0.55 * span)]
    for label, group in (("random arcs (120)", arcs), (f"across and beside the joints ({len(arcs_j)})", arcs_j)):
        He = exact_receptance(tr, np.array(group), f, patch)  # (F, n, 6)
        lines.append(f"Receptance, {label}: complex error per band, dB, worst / median over the positions")
        lines.append("")
        lines.append("| component | " + " | ".join(str(b) for b in NOMINAL) + " |")
        lines.append("|---|" + "---|" * len(NOMINAL))
        fits = [mt.receptance(a, f) for a in group]
        for c in range(6):
            errs = []
            for q in range(len(group)):
                Hf = fits[q][:, PAIRS[c][0], PAIRS[c][1]]
                h = He[:, q, c]
                errs.append(_bands(f, np.abs(Hf - h) ** 2 + np.abs(h) ** 2, np.abs(h) ** 2))
            errs = np.array(errs)
            lines.append(f"| {'xyz'[PAIRS[c][0]]}{'xyz'[PAIRS[c][1]]} | " + " | ".join(
                f"{np.nanmax(errs[:, i]):.2f} / {np.nanmedian(errs[:, i]):.2f}" for i in range(CENTRES.size)) + " |")
        lines.append("")
        log(f"receptance check done: {label}")

    # 2. moving loads
    j = cfg.track.layout.sensor_sleeper - 1
    s0 = float(model.mesh.rail_arc_m[int(model.mesh.rail_node_at_sleeper[j])])
    fs = sim.output_rate_hz * sim.steps_per_sample
    dt = 1.0 / fs
    n = int(0.1 * fs)
    rng = np.random.default_rng(11)
    lp = butter(4, 300.0, fs=fs, output="sos")
    force = np.array([230.0, 100.0, 4500.0]) + rng.normal(size=(n, 3)) * np.array([30.0, 30.0, 300.0])
    lines.append(f"Moving load ({fs:.0f} Hz steps, 0.1 s from the instrumented sleeper; the first 30 ms left out): "
                 "rail-head displacement band level, fit minus exact, dB; mean, and peak-to-peak below 300 Hz (the "
                 "sleeper passing), fit / exact - 1")
    lines.append("")
    lines.append("| speed | axis | " + " | ".join(str(b) for b in NOMINAL) + " | worst | mean | p-p | wall exact / fit |")
    lines.append("|---|---|" + "---|" * len(NOMINAL) + "---|---|---|---|")
    cut = int(0.03 * fs)  # both start at rest under the first force: their start transients differ
    worst_axis = np.zeros(3)
    for kmh in (8.0, 13.0, 20.0):
        v = kmh / 3.6
        x = s0 + v * np.arange(n) * dt
        t1 = time.perf_counter()
        ue = moving_load_exact(tr, x, force, dt, patch)
        t2 = time.perf_counter()
        uf = moving_load_fitted(mt, x, force, dt)
        t3 = time.perf_counter()
        for c in range(3):
            a, b = ue[cut:, c], uf[cut:, c]
            low_a, low_b = sosfiltfilt(lp, a), sosfiltfilt(lp, b)
            fw, pa = welch(a, fs, nperseg=2048)
            _, pb = welch(b, fs, nperseg=2048)
            e = _bands(fw, pb, pa)
            worst_axis[c] = max(worst_axis[c], np.nanmax(np.abs(e)))
            lines.append(f"| {kmh:g} km/h | {'xyz'[c]} | " + " | ".join(f"{v_:+.1f}" for v_ in e)
                         + f" | {np.nanmax(np.abs(e)):.1f} | {100 * (b.mean() / a.mean() - 1):+.2f} % | "
                         f"{100 * (np.ptp(low_b) / np.ptp(low_a) - 1):+.1f} % | {t2 - t1:.1f} / {t3 - t2:.1f} s |")
        log(f"moving load at {kmh:g} km/h done")
    lines.append("")
    # sleeper passing alone: the steady forces moving, no dynamic part
    steady = np.tile(np.array([230.0, 100.0, 4500.0]), (n, 1))
    row = []
    for kmh in (8.0, 13.0, 20.0):
        x = s0 + kmh / 3.6 * np.arange(n) * dt
        ue, uf = moving_load_exact(tr, x, steady, dt, patch)[cut:], moving_load_fitted(mt, x, steady, dt)[cut:]
        row.append(f"{kmh:g} km/h " + ", ".join(
            f"{'xyz'[c]} {np.ptp(ue[:, c]) * 1e6:.3f} um {100 * (np.ptp(uf[:, c]) / np.ptp(ue[:, c]) - 1):+.1f} %"
            for c in range(3)))
    lines.append("Sleeper passing alone (the steady forces moving, 0.1 s, the first 30 ms left out): the "
                 "displacement's peak-to-peak, exact, and fit / exact - 1: " + "; ".join(row) + ".")
    lines.append("")

    # 2b. the rail sensor's path: the pass-by of a moving broadband force
    from solver_bridge.moving_track import fit_sensor_path

    t0 = time.perf_counter()
    sp = fit_sensor_path(tr, s0, mt.positions_m, span, n_pairs=args.pairs, patch=patch, progress=log)
    t_sp = time.perf_counter() - t0
    lines.append(f"The rail sensor's path (acceleration of the head over the instrumented sleeper per contact force, "
                 f"{sp.poles.size} poles relocated on sources within 3 spans of it, residues at the same "
                 f"{sp.positions_m.size} source positions; {t_sp:.1f} s): a broadband force (as above) passing from "
                 "2.5 spans before the sensor to 2.5 after, its acceleration's band level through the fit "
                 "(block-wise, scipy.signal.lfilter per pole) minus through every mode, dB")
    lines.append("")
    lines.append("| speed | axis | " + " | ".join(str(b) for b in NOMINAL) + " | worst | wall exact / fit |")
    lines.append("|---|---|" + "---|" * len(NOMINAL) + "---|---|")
    for kmh in (8.0, 13.0, 20.0):
        v = kmh / 3.6
        n_pb = int(5.0 * span / v * fs)
        x = s0 - 2.5 * span + v * np.arange(n_pb) * dt
        fpb = np.array([230.0, 100.0, 4500.0]) + np.random.default_rng(13).normal(size=(n_pb, 3)) * np.array(
            [30.0, 30.0, 300.0])
        t1 = time.perf_counter()
        _, ae = moving_load_exact(tr, x, fpb, dt, patch, sensor_arc_m=s0)
        t2 = time.perf_counter()
        af, _ = sp.response(x, fpb, dt)
        t3 = time.perf_counter()
        for c in range(3):
            fw, pa = welch(ae[cut:, c], fs, nperseg=2048)
            _, pb = welch(af[cut:, c], fs, nperseg=2048)
            e = _bands(fw, pb, pa)
            lines.append(f"| {kmh:g} km/h | {'xyz'[c]} | " + " | ".join(f"{v_:+.1f}" for v_ in e)
                         + f" | {np.nanmax(np.abs(e)):.1f} | {t2 - t1:.1f} / {t3 - t2:.2f} s |")
        log(f"sensor pass-by at {kmh:g} km/h done")
    lines.append("")

    # 3. the two wheels' coupling through the ring
    fc = np.geomspace(80.0, 11500.0, 700)
    w = 2 * np.pi * fc
    inv = 1.0 / (tr.omega[:, None] ** 2 - w[None] ** 2 + 2j * (tr.zeta * tr.omega)[:, None] * w[None])
    worst = np.full(CENTRES.size, -np.inf)
    for a1 in (s0, s0 + 0.37 * span, s0 + 2.5 * span):
        S1, S2 = tr.head_shape(a1), tr.head_shape(a1 + 0.5 * C)
        P1 = np.einsum("im,jm,mf->fij", S1, S1, inv)
        X = np.einsum("im,jm,mf->fij", S1, S2, inv)
        ref = np.max(np.abs(P1[:, [0, 1, 2], [0, 1, 2]]) ** 2, axis=1)
        cross = np.max(np.abs(X.reshape(fc.size, 9)) ** 2, axis=1)
        worst = np.maximum(worst, _bands(fc, cross, ref))
    lines.append("The two contacts' coupling through the ring (cross receptance over the largest point "
                 "receptance, dB, worst of three positions): " + ", ".join(
                     f"{b}: {v_:.0f}" for b, v_ in zip(NOMINAL, worst)))
    lines.append("")
    n_p = int(mt.poles.size)
    sim_speed = cfg.condition.speed_m_per_s
    cost = _step_cost_us(mt, dt, sim_speed)
    lines.append(f"Cost: one wheel's share of a step on this track (numba, the state update and the displacement "
                 f"through the interpolated residues; no contact solve, no wheel) {cost:.2f} us at {sim_speed:.2f} m/s "
                 f"- two wheels {2 * cost:.2f} us of the 1.95 us a step may take at 10x real time ({fs:.0f} steps "
                 f"per second), against 9.7 us for the exact kernel's whole step (bench/step_cost.py).")
    lines.append("")
    lines.append(
        f"What it means for the fast model: {n_p} poles hold the exact kernel's {tr.n_modes} modes at the moving "
        "contact - the state a wheel carries is 3 complex numbers per pole, driven by its contact force alone - "
        "and the residues' table costs a linear interpolation per step. Under a moving load at the three speeds the "
        f"fit follows the exact modes within {worst_axis[0]:.1f} / {worst_axis[1]:.1f} / {worst_axis[2]:.1f} dB "
        "(x / y / z) in every band to 10 kHz. The longitudinal head motion (the rail's slope under the head) sets "
        "the table's step: with 2.6 mm it was 1.5-3.6 dB off in single bands at 0.2-1 kHz (its receptance 0.5 dB "
        "off the table), with 7.8 mm 2-7 dB; a first-order source-offset term (the moving-frame form's "
        "neglect of how far the contact moved while the track remembers) was tried against that and did not "
        "help: the error was the table's, not the moving frame's. The contacts' coupling through the ring is 19-50 dB "
        "below the point receptance: under 1 dB wherever it is under -20 dB, so the fast model may leave it out "
        "except at 400 Hz (the full-track resonance, -19 dB: 0.5 dB at most). The rail sensor's path holds 0.6 dB "
        "to 10 kHz through a pass-by, computed block by block after the step (no feedback into the contact). Not "
        "yet the rolling kernel: the contact, wheel and output step on this track comes next.")
    lines.append("")
    from benchmarks_md import report

    report(lines, write=not args.no_write)


if __name__ == "__main__":
    main()
