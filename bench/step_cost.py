"""What one step of the rolling kernel costs, and how much of it is the track: the
measured ground for a fast rolling model (issue 21).

    .venv/bin/python bench/step_cost.py [--no-write]

One core. Per configuration and rolling speed, microseconds per kernel step (best of
three 2 s runs; 51200 steps per simulated second, so 10x real time is 1.95 us per step):

- ``exact``: the default rig, every kept track mode stepped;
- ``lumped 1 kHz``: the modes above 1 kHz lumped per wheel and bank (``lump_above_hz``);
- ``track nearly gone``: the modes above 100 Hz lumped into coarse clusters (log width
  0.4, one damping class: a few dozen states per bank) - what the kernel costs with
  almost no track, i.e. the contact solve, the wheel assemblies, the knots and the
  outputs: the floor of any model that keeps this kernel's structure.

The cost that grows with the speed is the knots passed (a knot every 0.5 mm per wheel).
Then, for the last configuration at the nominal speed, its 1/3-octave band levels
against the exact model's (4 s): whether lumping everything is already a fast model.
Writes "Rolling step cost (issue 21)" in BENCHMARKS.md.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import functools  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SPEEDS = (1.8, 3.61, 7.2)


def _bands(x: np.ndarray, fs: float) -> np.ndarray:
    """(n, ch) -> (bands from 100 Hz, ch): the gap features' 1/3-octave sums of a Welch PSD."""
    from twin.gap.features import BAND_CENTRES_HZ, _third_octaves

    f, p = signal.welch(x.T - x.mean(axis=0)[:, None], fs, nperseg=4096, axis=-1)
    return _third_octaves(f, p)[:, BAND_CENTRES_HZ >= 99.0].T


def _passby(z: dict, fs: float, circ: float, sensor_arc: float, span: float) -> np.ndarray:
    """The rail sensor's band levels over the one-span windows centred on its sleeper
    (:func:`sensors.instruments.passby_windows`), the windows' periodograms averaged."""
    from sensors.instruments import passby_windows
    from twin.gap.features import BAND_CENTRES_HZ, _third_octaves

    acc, n = 0.0, 0
    for k in (1, 2):
        for a, b in passby_windows(z[f"w{k}_position"], sensor_arc, span, circ):
            if a == 0 or b >= z["rail_accel_s075"].shape[0]:
                continue  # a pass-by cut by the record's ends is not a whole window
            seg = z["rail_accel_s075"][a:b].T
            f, p = signal.periodogram(seg - seg.mean(axis=-1, keepdims=True), fs, window="hann", nfft=4096, axis=-1)
            acc, n = acc + p, n + 1
    return _third_octaves(f, acc / max(n, 1))[:, BAND_CENTRES_HZ >= 99.0].T


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    import solver_bridge.lumping as lumping
    import solver_bridge.rolling as rolling
    from benchmarks_md import report
    from twin.config import load_config

    base = load_config(None)
    configs = (("exact", 0.0, 0.1, 3), ("lumped 1 kHz", 1000.0, 0.1, 3), ("track nearly gone", 100.0, 0.4, 1))
    t_all = time.perf_counter()

    def cfg_for(split: float, speed: float):  # noqa: ANN202
        return dataclasses.replace(base, simulation=dataclasses.replace(base.simulation, lump_above_hz=split),
                                   condition=dataclasses.replace(base.condition, speed_m_per_s=speed))

    def use_clusters(rel_width: float, n_damping: int) -> None:
        rolling.lumped_track = functools.partial(lumping.lumped_track, rel_width=rel_width, n_damping=n_damping)
        rolling.joint_coherence = functools.partial(lumping.joint_coherence, rel_width=rel_width, n_damping=n_damping)

    rows = []
    for name, split, rw, nd in configs:
        use_clusters(rw, nd)
        cost = []
        for v in SPEEDS:
            best = np.inf
            for _rep in range(3):
                run = rolling.RollingRun(cfg_for(split, v).rolling_inputs(), duration_s=2.0)
                t = time.perf_counter()
                for _b in run.blocks(2.0):
                    pass
                best = min(best, time.perf_counter() - t)
            states = run.low.size + (3 * rolling.N_WHEELS * run.lumped.n_pseudo if run.lumped is not None else 0)
            cost.append(best / (2.0 * run.fs * run.sub) * 1e6)
            print(f"{name}, {v} m/s: {cost[-1]:.2f} us per step", file=sys.stderr, flush=True)
        slope = np.polyfit(SPEEDS, cost, 1)
        rows.append((name, states, cost, slope))
    # the coarse lumping against the exact model, nominal speed, 4 s
    v0 = base.condition.speed_m_per_s
    use_clusters(0.1, 3)
    ref = rolling.simulate(cfg_for(0.0, v0).rolling_inputs(), 4.0).arrays
    use_clusters(0.4, 1)
    fast = rolling.simulate(cfg_for(100.0, v0).rolling_inputs(), 4.0).arrays
    use_clusters(0.1, 3)
    fs = float(ref["fs"])
    lay = base.track.layout
    spans = np.asarray(lay.spans_m(), float)
    circ = float(spans.sum())
    sensor_arc = float(np.concatenate([[0.0], np.cumsum(spans)])[lay.sensor_sleeper - 1])
    span = float(spans[lay.sensor_sleeper - 1])
    from twin.gap.features import BAND_CENTRES_HZ

    CENTRES = BAND_CENTRES_HZ[BAND_CENTRES_HZ >= 99.0]  # noqa: N806
    lo = CENTRES <= 5100
    diffs = []
    for key, label in (("w1_contact_force", "wheel 1 contact force"), ("w1_wheel_accel", "wheel 1 acceleration"),
                       ("w1_axlebox_accel", "wheel 1 axle box")):
        d = _bands(fast[key], fs) - _bands(ref[key], fs)
        diffs += [(f"{label} {ax}", d[:, j]) for j, ax in enumerate("XYZ")]
    d = _passby(fast, fs, circ, sensor_arc, span) - _passby(ref, fs, circ, sensor_arc, span)
    diffs += [(f"rail sensor pass-by {ax}", d[:, j]) for j, ax in enumerate("XYZ")]

    lines = ["## Rolling step cost (issue 21)", "",
             f"Command: `.venv/bin/python bench/step_cost.py` on one core ({time.strftime('%Y-%m-%d')}, "
             f"{time.perf_counter() - t_all:.0f} s). Microseconds per kernel step (best of three 2 s runs; "
             "51200 steps per simulated second: 10x real time is 1.95 us per step, 20x 0.98 us); the last column "
             "the cost per m/s of speed (the knots passed, one every 0.5 mm per wheel), fitted over the three.", "",
             "| configuration | track states | " + " | ".join(f"{v:g} m/s" for v in SPEEDS) + " | per m/s |",
             "|---|---|" + "---|" * (len(SPEEDS) + 1)]
    for name, states, cost, slope in rows:
        lines.append(f"| {name} | {states} | " + " | ".join(f"{c:.2f} us" for c in cost) + f" | {slope[0]:.2f} us |")
    lines += ["", "The track nearly gone (modes above 100 Hz in coarse clusters) against the exact model, 4 s at "
              f"{v0:g} m/s, 1/3-octave bands: the worst band 100 Hz-5 kHz and 100 Hz-10 kHz (dB).", "",
              "| channel | worst 0.1-5 kHz | worst 0.1-10 kHz | at |", "|---|---|---|---|"]
    for label, d in diffs:
        j = int(np.nanargmax(np.abs(d)))
        lines.append(f"| {label} | {np.nanmax(np.abs(d[lo])):.1f} | {np.nanmax(np.abs(d)):.1f} | "
                     f"{CENTRES[j]:.0f} Hz {d[j]:+.1f} |")
    exact, gone = rows[0][2][1], rows[-1][2][1]
    lines += ["", f"At the nominal speed the exact model's step is {exact:.2f} us; with the track nearly gone it is "
              f"{gone:.2f} us, {rows[-1][1]} lumped states still in it: the contact solve, the two wheel assemblies, the "
              f"knots and the outputs cost most of that, so this kernel's structure runs at {1e6 / (51200 * gone):.1f}x "
              "real time at best, however small its track - a 10x model needs a leaner step as well as a smaller "
              "track. And lumping every mode above 100 Hz is not that track: the contact's X and the wheel's X some "
              "7 dB high at 400 Hz (the sleepers' longitudinal motions on the pads, clustered) and the rail sensor's "
              "pass-by far off above 3 kHz (a cluster of one frequency carries no propagation delay to the sensor, "
              "`solver_bridge/lumping.py`), against the 1 dB / 2 dB the issue asks. Timings on this 2-core machine "
              "scatter by about 1 us between runs; the speed column is a rough fit."]
    report(lines, write=not args.no_write)


if __name__ == "__main__":
    main()
