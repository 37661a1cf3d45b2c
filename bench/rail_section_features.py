"""What the rail's cross-section features do to the hammer peaks, picked as an
independent check would pick them (bench/fidelity.py's rule: local extrema of
20 log10 |A| with at least 1 dB prominence, minima for T1x/T2x, nearest within 15 %,
none counts 15 %).

Variants, each on the default rig unless named: the rigid-section beam (the default);
with the flexible web (``rail.flexible_web``); and any configurations given with
``--config`` (e.g. ``flexible-web``, the rig refitted with it). Per variant: the six lateral peaks, each
direction's mean error and all 18's mean and worst.

Run: ``.venv/bin/python bench/rail_section_features.py [--config FILE ...] [--points N]``
(writes its section into BENCHMARKS.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fidelity import KEYS, MISS, REFERENCE, extrema  # noqa: E402


def errors(track, ref: dict, n_points: int) -> dict[str, list[tuple[str, float, float | None]]]:  # noqa: ANN001
    from solver_bridge.frf import collocated_receptances, frequency_grid, hammer_vectors
    from solver_bridge.track_model import assemble

    model = assemble(track)
    f = frequency_grid(100.0, 10000.0, n_points)
    loads = np.array([hammer_vectors(model, d, track.layout.sensor_sleeper) for d in "zxy"])
    rec = collocated_receptances(model, loads, f)
    out: dict[str, list[tuple[str, float, float | None]]] = {}
    for i, d in enumerate("zxy"):
        acc = -((2 * np.pi * f) ** 2) * rec[:, i]
        ext = {False: extrema(f, acc, False)[0], True: extrema(f, acc, True)[0]}
        rows = []
        for name, t in ref[KEYS[d]].items():
            cf = ext[t.get("kind") == "anti-resonance"]
            j = int(np.argmin(np.abs(cf / t["f"] - 1))) if cf.size else -1
            if j < 0 or abs(cf[j] / t["f"] - 1) > MISS:
                rows.append((name, MISS, None))
            else:
                rows.append((name, abs(cf[j] / t["f"] - 1), float(cf[j])))
        out[d] = rows
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", action="append", default=[])
    ap.add_argument("--points", type=int, default=1200)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    from twin.config import load_config

    ref = json.loads(REFERENCE.read_text())
    base = load_config(None).track
    rail = base.rail
    variants = [
        ("default (rigid section, Saint-Venant torsion)", base),
        ("default + flexible web", dataclasses.replace(base, rail=dataclasses.replace(rail, flexible_web=True))),
    ] + [(f"`{c}`", load_config(c).track) for c in args.config]
    lat = list(ref[KEYS["y"]])
    lines = ["## Rail cross-section features and the hammer peaks", "",
             f"`.venv/bin/python bench/rail_section_features.py{''.join(' --config ' + c for c in args.config)}`: "
             f"{args.points} log points 100 Hz-10 kHz; peaks as in bench/fidelity.py (1 dB prominence, nearest "
             "within 15 %, none = 15 %).", "",
             "| variant | " + " | ".join(f"{n} ({ref[KEYS['y']][n]['f']})" for n in lat)
             + " | mean z | mean x | mean y | all 18: mean, worst | wall |",
             "|---|" + "---|" * (len(lat) + 5)]
    for label, track in variants:
        print(f"{label} ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        e = errors(track, ref, args.points)
        allv = [v for d in "zxy" for _, v, _ in e[d]]
        cells = [("none" if fr is None else f"{fr:.0f} ({100 * (fr / ref[KEYS['y']][n]['f'] - 1):+.1f} %)")
                 for n, _, fr in e["y"]]
        means = [f"{100 * np.mean([v for _, v, _ in e[d]]):.1f} %" for d in "zxy"]
        lines.append(f"| {label} | " + " | ".join(cells) + " | " + " | ".join(means)
                     + f" | {100 * np.mean(allv):.2f} %, {100 * np.max(allv):.1f} % | {time.perf_counter() - t0:.0f} s |")
    lines.append("")
    from benchmarks_md import report

    report(lines, write=not args.no_write)


if __name__ == "__main__":
    main()
