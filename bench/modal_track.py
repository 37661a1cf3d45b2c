"""Is the track that rolls the track that was calibrated? The rolling model's modal
receptances against the direct frequency-domain solve.

Points: the rail head over the instrumented sleeper (z at the head top, y at the gauge
face, x at the neutral axis - the hammer's points) and the transfer from the head half a
span before and after the sleeper to the head over it (the rail sensor's view of a wheel
in its pass-by window). Per 1/3-octave band from 100 Hz to 6.3 kHz: the band level of
|H| (energy mean over 24 points per band) of the modal model minus the direct solve;
and every direct-solve peak of at least 3 dB prominence, with the modal model's nearest.
Two modal models: the kept modes with the diagonal of the damping matrix (what the
rolling kernel integrates today) and their damped modes with the whole damping matrix
plus the residual flexibility of the modes above the basis's top
(:mod:`solver_bridge.damped_modes`).

Run: ``.venv/bin/python bench/modal_track.py [--config NAME|FILE]`` (writes its section
into BENCHMARKS.md). Builds the configuration's modal basis if it is not cached.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.signal import find_peaks

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CENTRES = 1000.0 * 2.0 ** (np.arange(-10, 9) / 3.0)  # 100 Hz .. 6.3 kHz (exact base-2 centres)
NOMINAL = [100, 125, 160, 200, 250, 315, 400, 500, 630, 800, 1000, 1250, 1600, 2000, 2500, 3150, 4000, 5000, 6300]


def band_db(f: np.ndarray, h: np.ndarray) -> np.ndarray:
    out = np.empty(CENTRES.size)
    for i, c in enumerate(CENTRES):
        s = (f >= c * 2 ** (-1 / 6)) & (f < c * 2 ** (1 / 6))
        out[i] = 10 * np.log10(np.mean(np.abs(h[s]) ** 2))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default=None)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    from solver_bridge.damped_modes import damped_modes, damped_point_receptance
    from solver_bridge.frf import point_receptance
    from solver_bridge.track_modal import modal_receptance, modal_track, node_point_shape
    from solver_bridge.track_model import assemble
    from twin.config import load_config

    cfg = load_config(args.config)
    t0 = time.perf_counter()
    model = assemble(cfg.track)
    print("modal basis (cached, or about 2 minutes to build) ...", file=sys.stderr, flush=True)
    tr = modal_track(model, cfg.simulation.modal_fmax_hz, cfg.simulation.rail_share_min,
                     keep_below_hz=cfg.simulation.keep_all_below_hz)
    print("damped modes of the kept modes ...", file=sys.stderr, flush=True)
    dm = damped_modes(tr)
    lo, hi = CENTRES[0] * 2 ** (-1 / 6), CENTRES[-1] * 2 ** (1 / 6)
    f = np.geomspace(lo, hi, 24 * CENTRES.size)
    sl = cfg.track.layout.sensor_sleeper
    node = int(model.mesh.rail_node_at_sleeper[sl - 1])
    half = cfg.track.mesh.rail_elements_per_span // 2
    pts = {"head": model.rail_point_offset("head"), "gauge": model.rail_point_offset("gauge"),
           "neutral": model.rail_point_offset("neutral")}
    cases = [("z point (head)", node, node, "head", 2), ("y point (gauge)", node, node, "gauge", 1),
             ("x point (neutral)", node, node, "neutral", 0),
             ("z sensor <- half span before", node - half, node, "head", 2),
             ("z sensor <- half span after", node + half, node, "head", 2),
             ("y sensor <- half span after", node + half, node, "gauge", 1)]
    lines = [f"## Rolling track against the direct solve ({args.config or 'default: calibrated'})", "",
             f"`.venv/bin/python bench/modal_track.py{' --config ' + args.config if args.config else ''}`: "
             f"{tr.n_modes} kept modes to {cfg.simulation.modal_fmax_hz:.0f} Hz ({dm.poles.size} damped poles, "
             f"{int(np.sum(~dm.conjugated))} of them real), against the direct solve (dampers as they are); modal "
             "minus direct per 1/3-octave band, dB; direct-solve peaks of >= 3 dB prominence and the modal model's "
             "nearest peak (MISS: none within 2 %). 'diagonal': the kept modes with the diagonal of the damping matrix, "
             "what the rolling kernel integrates today; 'damped + residual': their damped modes with the whole damping "
             "matrix, plus the static flexibility of the modes above the basis's top.", "",
             "| receptance | model | " + " | ".join(str(c) for c in NOMINAL) + " | worst | peaks (direct -> modal) |",
             "|---|---|" + "---|" * (len(NOMINAL) + 2)]
    for name, a, b, where, d in cases:
        e = np.zeros(3)
        e[d] = 1.0
        va = model.point_vector(a, pts[where], e)
        vb = model.point_vector(b, pts[where], e)
        direct = point_receptance(model, va, vb, f)
        sa = node_point_shape(tr, a, pts[where])[d]
        sb = node_point_shape(tr, b, pts[where])[d]
        models = {"diagonal": modal_receptance(tr, sa, sb, f),
                  "damped + residual": damped_point_receptance(tr, dm, a, pts[where], e, b, pts[where], e, f)}
        bd = band_db(f, direct)
        ip, _ = find_peaks(20 * np.log10(np.abs(direct)), prominence=3.0)
        for label, modal in models.items():
            diff = band_db(f, modal) - bd
            im, _ = find_peaks(20 * np.log10(np.abs(modal)), prominence=1.0)
            pk = []
            for i in ip:
                j = im[np.argmin(np.abs(f[im] / f[i] - 1))] if im.size else None
                pk.append(f"{f[i]:.0f}->{f[j]:.0f}" + ("" if abs(f[j] / f[i] - 1) <= 0.02 else " (MISS)")
                          if j is not None else f"{f[i]:.0f}->none (MISS)")
            lines.append(f"| {name} | {label} | " + " | ".join(f"{x:+.1f}" for x in diff)
                         + f" | {np.max(np.abs(diff)):.1f} | " + ", ".join(pk) + " |")
        print(f"  {name} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    lines += ["", f"Wall time {time.perf_counter() - t0:.0f} s.", ""]
    from benchmarks_md import report

    report(lines, write=not args.no_write)


if __name__ == "__main__":
    main()
