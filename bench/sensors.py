"""Virtual-instrument benchmark: throughput of the whole sensor chain, and what the
dynamometer and its inertia compensation make of the contact force, per band.

Run: ``.venv/bin/python bench/sensors.py [--duration 4]`` (one core; BLAS pinned to
one thread). It simulates ``--duration`` seconds of the nominal condition (the modal
basis comes from the cache, or is built once), then times all instruments of both
wheels (6 dynamometer axes, 6 axle-box accelerometers, the 3D rail sensor, DAQ chain
with noise floors) fed in 0.1 s blocks as a live twin feeds them, with the
compensation off and on, at 25.6 and 51.2 kHz. Writes ``bench/out/sensors_*.png`` and
the "Virtual instruments (issue 4)" section of BENCHMARKS.md.
Target (issue 4): sensor processing at least 100x real time.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BANDS = [(100, 300), (300, 600), (600, 1000), (1000, 1200), (1200, 1600), (1600, 2500), (2500, 4000),
         (4000, 6300), (6300, 10000)]


def _band_db(x, fs, lo, hi):
    from scipy.signal import welch

    f, p = welch(x - x.mean(), fs, nperseg=int(fs / 25))
    s = (f >= lo) & (f < hi)
    return 10 * np.log10(np.sum(p[s]) * (f[1] - f[0]))


def _throughput(cfg, sig, compensation, rate, block_s=0.1, repeats=3):
    n = len(sig["t"])
    fs = float(sig["fs"])
    step = int(round(block_s * fs))
    per = {k: v for k, v in sig.items() if np.ndim(v) and len(v) == n}
    cfg = dataclasses.replace(cfg, daq=dataclasses.replace(cfg.daq, sample_rate_hz=rate))
    best = np.inf
    for _ in range(repeats):
        ins = cfg.instruments(compensation=compensation)
        ins.process({k: v[:step] for k, v in per.items()})  # compile / warm
        ins = cfg.instruments(compensation=compensation)
        t = time.perf_counter()
        for a in range(0, n, step):
            ins.process({k: v[a:a + step] for k, v in per.items()})
        best = min(best, time.perf_counter() - t)
    return (n / fs) / best, best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=4.0)
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from solver_bridge.rolling import simulate
    from twin.config import load_config

    cfg = load_config(None)
    sig = simulate(cfg.rolling_inputs(), args.duration).arrays
    fs = float(sig["fs"])
    rows = []
    for rate in (25600.0, 51200.0):
        for comp in (False, True):
            rtf, wall = _throughput(cfg, sig, comp, rate)
            rows.append((rate, comp, rtf, wall))
    # band errors of the dynamometer against the true contact force
    err = {}
    for comp in (False, True):
        ins = cfg.instruments(compensation=comp)
        blocks = {b.instrument: b for b in ins.process(sig)}
        for k in (1, 2):
            name = f"wheel{k}/dynamometer_compensated" if comp else f"wheel{k}/dynamometer"
            for ax in range(3):
                err[(comp, k, ax)] = [_band_db(blocks[name].values[:, ax], ins.rate, lo, hi)
                                      - _band_db(sig[f"w{k}_contact_force"][:, ax], fs, lo, hi) for lo, hi in BANDS]
        if not comp:
            aba = blocks["wheel1/axlebox"].values
            aba_rate = ins.rate
    out = ROOT / "bench" / "out"
    out.mkdir(parents=True, exist_ok=True)
    centres = [np.sqrt(lo * hi) for lo, hi in BANDS]
    fig, axs = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax in range(3):
        for comp, style in ((False, "o-"), (True, "s-")):
            axs[ax].semilogx(centres, err[(comp, 1, ax)], style, label="compensated" if comp else "uncompensated")
        axs[ax].axhline(0, color="k", lw=0.8)
        axs[ax].axvline(1200, color="grey", ls=":")
        axs[ax].set_title(f"wheel 1, {'XYZ'[ax]}: dynamometer / contact force")
        axs[ax].set_xlabel("band centre [Hz]")
        axs[ax].grid(True, which="both", alpha=0.3)
    axs[0].set_ylabel("band level error [dB]")
    axs[0].legend()
    fig.tight_layout()
    fig.savefig(out / "sensors_dynamometer_bands.png", dpi=110)
    from scipy.signal import welch

    fig, axs = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax in range(3):
        f, p = welch(sig["w1_wheel_centre_accel"][:, ax], fs, nperseg=4096)
        fa, pa = welch(aba[:, ax], aba_rate, nperseg=2048)
        axs[ax].semilogy(f, p, label="wheel centre (solver)")
        axs[ax].semilogy(fa, pa, label="ABA reading (DAQ)")
        axs[ax].set_xlim(0, 10000)
        axs[ax].set_title(f"wheel 1, {'XYZ'[ax]}")
        axs[ax].set_xlabel("frequency [Hz]")
    axs[0].set_ylabel("PSD [(m/s^2)^2/Hz]")
    axs[0].legend()
    fig.tight_layout()
    fig.savefig(out / "sensors_aba_vs_wheel.png", dpi=110)

    lines = [
        "## Virtual instruments (issue 4)",
        "",
        f"Command: `.venv/bin/python bench/sensors.py --duration {args.duration:g}` on {platform.machine()}, one core, "
        f"Python {platform.python_version()}. All instruments of both wheels (15 channels: 2 x 3 dynamometer axes, "
        "2 x 3 axle-box accelerometers, the 3D rail sensor; anti-alias filter, decimation, noise floor, 24-bit ADC), "
        "fed in 0.1 s blocks; best of 3.",
        "",
        "| DAQ rate | compensation | wall per simulated second | real-time factor | target |",
        "|---|---|---|---|---|",
    ]
    for rate, comp, rtf, wall in rows:
        lines.append(f"| {rate / 1000:g} kHz | {'on' if comp else 'off'} | {1000 * wall / args.duration:.1f} ms | "
                     f"{rtf:.0f}x | >= 100x |")
    lines += ["", "Dynamometer band level minus true contact force level, wheel 1 (dB; 25.6 kHz DAQ):", "",
              "| band [Hz] | " + " | ".join(f"{lo}-{hi}" for lo, hi in BANDS) + " |",
              "|---|" + "---|" * len(BANDS)]
    for ax in range(3):
        for comp in (False, True):
            lines.append(f"| {'XYZ'[ax]} {'compensated' if comp else 'uncompensated'} | "
                         + " | ".join(f"{v:+.1f}" for v in err[(comp, 1, ax)]) + " |")
    lines += ["", "Plots: `bench/out/sensors_dynamometer_bands.png`, `bench/out/sensors_aba_vs_wheel.png`.", ""]
    from benchmarks_md import publish

    publish(lines)


if __name__ == "__main__":
    main()
