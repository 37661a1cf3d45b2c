"""Where a local defect shows: the dynamometer force sleeper by sleeper (each axis, five
bands) with a lost pad or a missing clip at a site, against the same recording without
it (same rail roughness, same DAQ noise: the difference is the defect alone), beside the
scatter of the same levels between two other rail roughness realisations.

    .venv/bin/python bench/local_defect_signature.py --duration 10 --pads 20,43,62 --clips 30,61

10 s library-case recordings (``twin.gap.blind.make_measured``: the whole instrument
chain and its noise). Prints a Markdown table: per axis and band, the largest change
within two sleepers of the site, the largest change further than 12 sleepers away, and
the scatter (standard deviation over the ring of the difference of two realisations,
over the square root of 2).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import signal

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # bench/sensors.py would shadow the package

BANDS_HZ = ((5.0, 60.0), (60.0, 600.0), (600.0, 1600.0), (1600.0, 3200.0), (3200.0, 6000.0))
EDGE_S = 0.05


def sleeper_levels(rec, n_sl: int) -> dict[str, np.ndarray]:  # noqa: ANN001
    """axis -> (band, sleeper) level, dB re 1 N^2, both wheels pooled."""
    out = {}
    e = int(EDGE_S * rec.fs_hz)
    for ax in "XYZ":
        rows = []
        for lo, hi in BANDS_HZ:
            sos = signal.butter(4, (lo, hi), btype="bandpass", fs=rec.fs_hz, output="sos")
            acc, cnt = np.zeros(n_sl), np.zeros(n_sl)
            for k in (1, 2):
                z = rec.channels[f"wheel{k}/dynamometer/{ax}"]
                hp = signal.sosfiltfilt(sos, z - z.mean())
                s = np.clip(rec.sleeper[k], 1, n_sl) - 1
                w = np.ones(z.size)
                w[:e] = w[-e:] = 0.0
                acc += np.bincount(s, w * hp**2, n_sl)
                cnt += np.bincount(s, w, n_sl)
            with np.errstate(divide="ignore", invalid="ignore"):
                rows.append(10 * np.log10(acc / cnt))
        out[ax] = np.array(rows)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--pads", default="20,43,62", help="sleepers of the lost pads (one recording each)")
    ap.add_argument("--clips", default="30,61", help="clipped sleepers of the missing clips")
    ap.add_argument("--roughness-seed", type=int, default=3011)
    args = ap.parse_args()

    from twin.config import load_config
    from twin.gap.blind import make_measured
    from twin.gap.record import load_record

    cfg = load_config(None)
    n_sl = cfg.track.layout.n_sleepers
    t0 = time.perf_counter()
    cases = [("lost_pad_support", int(s)) for s in args.pads.split(",") if s] + \
            [("missing_clip", int(s)) for s in args.clips.split(",") if s]
    for name, s in cases:
        if name == "missing_clip" and s not in cfg.track.layout.clipped_sleepers:
            sys.exit(f"--clips: sleeper {s} has no clip (clipped: {list(cfg.track.layout.clipped_sleepers)})")

    def record(effects: dict, rseed: int, tmp: str) -> dict[str, np.ndarray]:
        p = Path(tmp) / "rec.mcap"
        case = {"case": 0, "roughness_seed": rseed, "noise_seed": 777, "effects": effects, "outside": None,
                "kind": "library"}
        make_measured(cfg, case, args.duration, p)
        lv = sleeper_levels(load_record(p), n_sl)
        p.unlink()
        print(f"  recorded {effects or 'no effect'} (roughness seed {rseed}; {time.perf_counter() - t0:.0f} s)",
              file=sys.stderr, flush=True)
        return lv

    with tempfile.TemporaryDirectory(prefix="vtrack-local-") as tmp:
        base = record({}, args.roughness_seed, tmp)
        r2, r3 = record({}, args.roughness_seed + 1, tmp), record({}, args.roughness_seed + 2, tmp)
        rows = []
        for name, s in cases:
            lv = record({name: {"sleeper": float(s)}}, args.roughness_seed, tmp)
            rows.append((name, s, {ax: lv[ax] - base[ax] for ax in "XYZ"}))
    names = [f"{lo:g}-{hi:g} Hz" for lo, hi in BANDS_HZ]
    print(f"`.venv/bin/python bench/local_defect_signature.py --duration {args.duration:g} --pads {args.pads} "
          f"--clips {args.clips} --roughness-seed {args.roughness_seed}` ({time.perf_counter() - t0:.0f} s)\n")
    print("| defect | axis | " + " | ".join(names) + " |")
    print("|---|---|" + "---|" * len(names))
    for ax in "XYZ":
        sc = np.nanstd(r2[ax] - r3[ax], axis=1) / np.sqrt(2)
        print(f"| scatter between realisations | {ax} | " + " | ".join(f"{v:.1f}" for v in sc) + " |")
    for name, s, d in rows:
        for ax in "XYZ":
            near = d[ax][:, s - 3:s + 2]
            i = np.nanargmax(np.abs(near), axis=1)
            far = np.nanmax(np.abs(np.delete(d[ax], np.r_[s - 13:s + 12] % n_sl, axis=1)), axis=1)
            cells = [f"{near[b, i[b]]:+.1f} / {far[b]:.1f}" for b in range(len(BANDS_HZ))]
            print(f"| {name} at {s} (near / far) | {ax} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
