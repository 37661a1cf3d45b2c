"""How well the gap fit's effect responses stand for direct twin runs: the out-of-round
ring's quadratic form against the old linear scaling, and the wheelset mode's knots.

    .venv/bin/python bench/gap_responses.py

4 s twin runs with the responses' own roughness seed (0), on 2 local workers. For each
test point inside an effect's prior: the response the diagnosis builds from its runs,
against a direct run at that point - rms of the difference over the rms of the direct
change, per feature group (band levels, the ring's mean forces, sleeper levels). Writes
"Gap: the effect responses against direct runs (issue 19)" in BENCHMARKS.md
(``--no-write``: print only).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # bench/sensors.py would shadow the package

RING_POINTS = ((1.63, 1.82), (1.46, 2.49), (1.0, 0.0), (2.5, 1.2), (3.0, 0.207), (3.7, 2.9))
WHEELSET_POINTS = (700.0, 1300.0, 1542.0)
GROUPS = ("bands", "ring", "sleeper")


def _rel(d: np.ndarray, pred: np.ndarray, m: np.ndarray) -> float:
    m = m & np.isfinite(d) & np.isfinite(pred)
    return float(np.sqrt(np.mean((d[m] - pred[m]) ** 2) / np.mean(d[m] ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    from bench.benchmarks_md import report
    from solver_bridge.effects import LIBRARY
    from twin.config import load_config
    from twin.gap.diagnosis import KNOTS, RING_PHASES, GapSession, Layout, _interp_delta, _knots, ring_form

    cfg = load_config(None)
    t0 = time.perf_counter()
    ring, ws = LIBRARY["ring_out_of_round"], LIBRARY["wheelset_flexibility"]
    hi = ring.parameters[0].hi
    p_ws = ws.parameters[0]
    old_knots = [p_ws.lo + f * (p_ws.hi - p_ws.lo) for f in KNOTS]
    sess = GapSession(cfg, 2)
    try:
        runs = sess.runs
        k0 = runs.submit({}, 4.0, 0)
        k_ring = [runs.submit({ring.name: {"amplitude_mrad": hi, "phase_rad": ph}}, 4.0, 0) for ph in RING_PHASES]
        k_ring_at = [runs.submit({ring.name: {"amplitude_mrad": a, "phase_rad": ph}}, 4.0, 0) for a, ph in RING_POINTS]
        ws_values = sorted(set(_knots(ws)) | set(old_knots) | set(WHEELSET_POINTS))
        k_ws = {v: runs.submit({ws.name: {p_ws.name: v}}, 4.0, 0) for v in ws_values}
        print(f"gap_responses: {runs.n_runs} runs of 4 s on 2 workers", file=sys.stderr, flush=True)
        base = runs.result(k0)
        lay = Layout(base.channels, base.ring_channels, cfg.track.layout.n_sleepers)
        b = lay.flat(base.combine())
        flat = lambda k: lay.flat(runs.result(k).combine())  # noqa: E731
        ring_runs = [flat(k) for k in k_ring]
        ring_at = [flat(k) for k in k_ring_at]
        ws_d = {v: flat(k) - b for v, k in k_ws.items()}
    finally:
        sess.close()
    grp = lay.groups()
    form = ring_form(lay, b, ring_runs, hi)
    dc, ds = ring_runs[0] - b, ring_runs[1] - b
    lines = ["## Gap: the effect responses against direct runs (issue 19)", "",
             f"Command: `.venv/bin/python bench/gap_responses.py` (commit "
             f"{subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True, text=True, cwd=ROOT).stdout.strip()}"
             f", {time.perf_counter() - t0:.0f} s). 4 s twin runs, roughness seed 0 (the responses' own); per feature "
             "group, rms of (response - direct run) over rms of the direct run's change.", "",
             "ring_out_of_round: the diagnosis's quadratic form in the AoA variation's cos/sin parts (five runs at "
             f"{hi:g} mrad, phases 0, pi/4, pi/2, 3 pi/4, pi/8), against the linear scaling of the dB change of the "
             "cos and sin runs it replaced:", "",
             "| amplitude (mrad) | phase (rad) | bands: quadratic / linear | ring: quadratic / linear | "
             "sleeper: quadratic / linear |", "|---|---|---|---|---|"]
    for (a, ph), f in zip(RING_POINTS, ring_at):
        d = f - b
        q = form(a, ph)
        lin = a / hi * (math.cos(2 * ph) * dc + math.sin(2 * ph) * ds)
        cells = [f"{_rel(d, q, grp == g):.0%} / {_rel(d, lin, grp == g):.0%}" for g in range(3)]
        lines.append(f"| {a:g} | {ph:g} | " + " | ".join(cells) + " |")
    lines += ["", f"wheelset_flexibility: the knots of the fit ({', '.join(f'{v:.0f}' for v in _knots(ws))} Hz, "
              "linear in log frequency) against the three it had (" + ", ".join(f"{v:.0f}" for v in old_knots) +
              " Hz, linear in frequency); band and sleeper levels:", "",
              "| frequency (Hz) | seven knots, log f | three knots |", "|---|---|---|"]
    level = grp != 1
    for v in WHEELSET_POINTS:
        new = _interp_delta(_knots(ws), [ws_d[x] for x in _knots(ws)], np.array([v]), log=True)[0]
        old = _interp_delta(old_knots, [ws_d[x] for x in old_knots], np.array([v]))[0]
        lines.append(f"| {v:.0f} | {_rel(ws_d[v], new, level):.0%} | {_rel(ws_d[v], old, level):.0%} |")
    lines += ["", "- The ring: a level's power is quadratic in the local AoA variation and even in it where the creep "
              "force's own AoA is small - one sign of the variation raises a sleeper's lateral level as much as the "
              "other - so the linear scaling got the sign wrong at the opposite phase; the mean forces are linear "
              "either way.",
              "- The wheelset mode is tuned by its own spring on top of the tuned assembly (`WheelMode.tuned_alone`): "
              "the rig's springs stay as they are and every eigenfrequency moves continuously with the mode's. The "
              "refit of every spring it replaced re-tuned the axle's bending spring to the added mode at 1.27-1.54 kHz "
              "and swapped branches back at 1.6 kHz (there 96 % at 1542 Hz). What is left near 1.5 kHz: the added "
              "mode takes a kilogram of the hub's lateral mass from the axle's lateral mode, which it pushes from "
              "2.37 to 2.99 kHz between the last two knots - the response bends there faster than between the others."]
    report(lines, write=not args.no_write)


if __name__ == "__main__":
    main()
