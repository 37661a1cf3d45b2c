"""How large a missing clip's signature is against the scatter the diagnosis must see it
through (issue 19): the physics behind its detection limit.

Run: ``.venv/bin/python bench/missing_clip_signature.py [--duration 4] [--seeds 3] [--sites 75,30]``
(one core). For each roughness seed the default rig is run without and with the clip of
each site missing (same seed: the difference is the effect alone); prints, per site:

- the vertical contact force's level (dB) in the diagnosis's sleeper bands while a wheel
  is within half a span of the site, both wheels pooled: the effect (mean over seeds of
  with minus without) against the scatter between roughness seeds of that level at that
  sleeper - the scatter a twin whose roughness is not the rig's sees, and which more laps
  do not average away (the rail's roughness is the same every lap);
- at the rail sensor's sleeper, the rail sensor's pass-by band levels (one span centred on
  it, 1/3 octaves 100 Hz-10 kHz): the effect per band against the scatter between seeds
  of one pass-by's level.

Physical arrays (no DAQ): what the instruments could see at best. Nothing is written
outside stdout.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _run(cfg, effects: dict, seed: int, duration_s: float) -> tuple[dict, float]:
    from solver_bridge.effect_run import run_physics
    from solver_bridge.effects import apply_effects

    inp = cfg.rolling_inputs()
    inp = dataclasses.replace(inp, roughness=dataclasses.replace(inp.roughness, seed=seed))
    from solver_bridge.rolling import nearest_sleeper

    run = run_physics(apply_effects(inp, effects), duration_s)
    a = dict(run.arrays)
    lay = cfg.track.layout
    spans = np.asarray(lay.spans_m(), float)
    arcs = np.concatenate([[0.0], np.cumsum(spans)[:-1]])
    for k in (1, 2):
        a[f"w{k}_sleeper"] = nearest_sleeper(np.mod(a[f"w{k}_position"], lay.circumference_m), arcs, lay.circumference_m)
    return a, run.fs_hz


def sleeper_levels(a: dict, fs: float, site: int, bands_hz) -> np.ndarray:  # noqa: ANN001
    """Fz level (dB re 1 N^2, mean power) in each band while a wheel is at ``site``."""
    out = []
    for lo, hi in bands_hz:
        sos = signal.butter(4, (lo, hi), btype="bandpass", fs=fs, output="sos")
        p, n = 0.0, 0
        for k in (1, 2):
            z = a[f"w{k}_contact_force"][:, 2]
            at = a[f"w{k}_sleeper"] == site
            p += float(np.sum(signal.sosfiltfilt(sos, z - z.mean())[at] ** 2))
            n += int(at.sum())
        out.append(10 * np.log10(p / n) if n else np.nan)
    return np.array(out)


def passby_levels(a: dict, fs: float, sensor: int) -> np.ndarray:
    """The rail sensor's band levels (axis x band), mean in dB over its pass-by windows."""
    from twin.gap.features import _window_band_levels

    acc, n = 0.0, 0
    for k in (1, 2):
        idx = np.flatnonzero(a[f"w{k}_sleeper"] == sensor)
        for r in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if idx.size else []:
            if r[0] == 0 or r[-1] + 1 >= len(a["t"]):
                continue  # cut by the run's ends
            acc = acc + _window_band_levels(a[f"rail_accel_s{sensor:03d}"][r[0]:r[-1] + 1].T, fs)
            n += 1
    return acc / n if n else np.full((3, 27), np.nan)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--sites", default="75,30")
    args = ap.parse_args()
    from twin.config import load_config
    from twin.gap.features import BAND_CENTRES_HZ, SLEEPER_AXES
    from twin.gap.features import SLEEPER_BANDS_HZ as ALL_BANDS

    SLEEPER_BANDS_HZ = tuple(b for b, ax in zip(ALL_BANDS, SLEEPER_AXES) if ax == "Z")  # the vertical force's

    cfg = load_config(None)
    sensor = cfg.track.layout.sensor_sleeper
    sites = [int(s) for s in args.sites.split(",")]
    clipped = set(cfg.track.layout.clipped_sleepers)
    for s in sites:
        if s not in clipped:
            sys.exit(f"--sites: sleeper {s} has no clip (clipped: {sorted(clipped)})")
    t0 = time.perf_counter()
    base, eff = [], {s: [] for s in sites}
    for seed in range(args.seeds):
        print(f"seed {seed}: without and with each missing clip ({time.perf_counter() - t0:.0f} s)", file=sys.stderr,
              flush=True)
        a, fs = _run(cfg, {}, seed, args.duration)
        base.append((sleeper_levels_all(a, fs, sites, SLEEPER_BANDS_HZ), passby_levels(a, fs, sensor)))
        for s in sites:
            b, _ = _run(cfg, {"missing_clip": {"sleeper": float(s)}}, seed, args.duration)
            eff[s].append((sleeper_levels_all(b, fs, [s], SLEEPER_BANDS_HZ)[s], passby_levels(b, fs, sensor)))
    print(f"`.venv/bin/python bench/missing_clip_signature.py --duration {args.duration:g} --seeds {args.seeds} "
          f"--sites {args.sites}` ({time.perf_counter() - t0:.0f} s)\n")
    names = [f"{lo / 1e3:g}-{hi / 1e3:g} kHz" for lo, hi in SLEEPER_BANDS_HZ]
    print("| site | vertical force at the site, " + " / ".join(names) + ": effect | scatter between roughness seeds |")
    print("|---|---|---|")
    for s in sites:
        d = np.mean([e[0] - b[0][s] for e, b in zip(eff[s], base)], axis=0)
        sc = np.std([b[0][s] for b in base], axis=0, ddof=1) if args.seeds > 1 else np.full(len(names), np.nan)
        print(f"| {s} | " + " / ".join(f"{v:+.1f}" for v in d) + " dB | " + " / ".join(f"{v:.1f}" for v in sc) + " dB |")
    if sensor in sites:
        sel = BAND_CENTRES_HZ >= 90
        d = np.mean([e[1] - b[1] for e, b in zip(eff[sensor], base)], axis=0)[:, sel]
        sc = np.std([b[1] for b in base], axis=0, ddof=1)[:, sel] if args.seeds > 1 else np.full_like(d, np.nan)
        print(f"\nRail sensor's pass-by levels, clip at its sleeper {sensor} missing: effect / scatter between seeds (dB)\n")
        print("| axis | " + " | ".join(f"{c:.0f}" for c in BAND_CENTRES_HZ[sel]) + " |")
        print("|---|" + "---|" * int(sel.sum()))
        for i, ax in enumerate("XYZ"):
            print(f"| {ax} | " + " | ".join(f"{x:+.1f} / {y:.1f}" for x, y in zip(d[i], sc[i])) + " |")


def sleeper_levels_all(a: dict, fs: float, sites: list[int], bands_hz) -> dict[int, np.ndarray]:  # noqa: ANN001
    return {s: sleeper_levels(a, fs, s, bands_hz) for s in sites}


if __name__ == "__main__":
    main()
